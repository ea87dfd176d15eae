// Depth-only pass: the colour writes are masked off.
out vec4 f_radiance;

void main() {
    f_radiance = vec4(0.0);
}
