// Vertical blur half (when BLUR), vignetting, sensor noise, gamma: the GLSL twin of
// water.post_process(). render_gl.py prepends #version and the BLUR / VIGNETTING / NOISE defines.
uniform sampler2D u_radiance;
uniform float u_weights[5];
uniform vec3 u_b_inf;
uniform vec4 u_intrinsics;  // fx, fy, cx, cy
uniform float u_vignetting;
uniform float u_read_noise;
uniform float u_shot_noise;
uniform sampler2D u_noise_field;  // RGB16F standard normal, NOISE_FIELD square
uniform ivec2 u_noise_offset;
out vec4 f_colour;

vec3 radiance_at(ivec2 p) {
    vec4 t = texelFetch(u_radiance, p, 0);
    return t.a > 0.0 ? t.rgb : u_b_inf;
}

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
#ifdef BLUR
    int last = textureSize(u_radiance, 0).y - 1;
    vec3 img = vec3(0.0);
    for (int k = -2; k <= 2; ++k) {
        img += u_weights[k + 2] * radiance_at(ivec2(p.x, clamp(p.y + k, 0, last)));
    }
#else
    vec3 img = radiance_at(p);
#endif
#ifdef VIGNETTING
    vec2 xn = (vec2(p) - u_intrinsics.zw) / u_intrinsics.xy;
    img *= pow(1.0 + dot(xn, xn), -2.0 * u_vignetting);
#endif
#ifdef NOISE
    vec3 g = texelFetch(u_noise_field, (p + u_noise_offset) & (NOISE_FIELD - 1), 0).rgb;
    img += sqrt(u_read_noise * u_read_noise + u_shot_noise * max(img, 0.0)) * g;
#endif
    f_colour = vec4(pow(clamp(img, 0.0, 1.0), vec3(1.0 / 2.2)), 1.0);
}
