// Depth-only seabed for the multisampled object pass (see resolve.frag).
uniform mat4 u_clip_sps;
in vec3 a_position;

void main() {
    gl_Position = u_clip_sps * vec4(a_position, 1.0);
}
