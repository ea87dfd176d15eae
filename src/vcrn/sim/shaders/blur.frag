// Horizontal half of the separable Gaussian blur (water.post_process); pixels that nothing
// covered (alpha 0) read as the veiling light.
uniform sampler2D u_radiance;
uniform float u_weights[5];
uniform vec3 u_b_inf;
out vec4 f_radiance;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    int last = textureSize(u_radiance, 0).x - 1;
    vec3 acc = vec3(0.0);
    for (int k = -2; k <= 2; ++k) {
        vec4 t = texelFetch(u_radiance, ivec2(clamp(p.x + k, 0, last), p.y), 0);
        acc += u_weights[k + 2] * (t.a > 0.0 ? t.rgb : u_b_inf);
    }
    f_radiance = vec4(acc, 1.0);
}
