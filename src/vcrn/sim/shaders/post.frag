// Vertical blur half (when BLUR), vignetting, sensor noise, gamma: the GLSL twin of
// water.post_process(). render_gl.py prepends #version and the BLUR / VIGNETTING / NOISE defines.
uniform sampler2D u_radiance;
uniform float u_weights[5];
uniform vec3 u_b_inf;
uniform vec4 u_intrinsics;  // fx, fy, cx, cy
uniform float u_vignetting;
uniform float u_read_noise;
uniform float u_shot_noise;
uniform uint u_noise_salt;
out vec4 f_colour;

uint lowbias32(uint x) {
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    x *= 0x846ca68bu;
    x ^= x >> 16u;
    return x;
}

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
    uint base = lowbias32(uint(p.x) + lowbias32(uint(p.y) ^ u_noise_salt));
    for (int c = 0; c < 3; ++c) {
        uint h = base + uint(2 * c);
        float u1 = (float(lowbias32(h) >> 8u) + 0.5) / 16777216.0;
        float u2 = float(lowbias32(h + 1u) >> 8u) / 16777216.0;
        float g = sqrt(-2.0 * log(u1)) * cos(6.2831853 * u2);
        img[c] += sqrt(u_read_noise * u_read_noise + u_shot_noise * max(img[c], 0.0)) * g;
    }
#endif
    f_colour = vec4(pow(clamp(img, 0.0, 1.0), vec3(1.0 / 2.2)), 1.0);
}
