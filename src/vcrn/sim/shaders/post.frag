// Blur (when BLUR), vignetting, sensor noise, gamma: the GLSL twin of water.post_process().
// render_gl.py prepends #version and the BLUR / VIGNETTING / NOISE defines. The blur is the
// separable 3-tap Gaussian (w1, w0, w1) in four bilinear fetches at (+-t, +-t), t = 2 w1: each
// axis then weighs its neighbours t/2 = w1 and the centre 1 - t = w0. Pixels that nothing covered
// hold the veiling light (the targets are cleared to it), so the filter may read them.
uniform sampler2D u_radiance;  // LINEAR, clamped at the border (the blur replicates the edge)
uniform float u_blur_offset;   // t
uniform vec4 u_intrinsics;  // fx, fy, cx, cy
uniform float u_vignetting;
uniform float u_read_noise;
uniform float u_shot_noise;
uniform sampler2D u_noise_field;  // RGB16F standard normal, NOISE_FIELD square
uniform ivec2 u_noise_offset;
out vec4 f_colour;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
#ifdef BLUR
    vec2 texel = 1.0 / vec2(textureSize(u_radiance, 0));
    vec2 c = gl_FragCoord.xy * texel;
    vec2 t = u_blur_offset * texel;
    vec3 img = 0.25 * (textureLod(u_radiance, c + vec2(-t.x, -t.y), 0.0).rgb
        + textureLod(u_radiance, c + vec2(t.x, -t.y), 0.0).rgb
        + textureLod(u_radiance, c + vec2(-t.x, t.y), 0.0).rgb
        + textureLod(u_radiance, c + vec2(t.x, t.y), 0.0).rgb);
#else
    vec3 img = texelFetch(u_radiance, p, 0).rgb;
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
