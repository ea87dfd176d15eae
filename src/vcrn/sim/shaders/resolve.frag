// Multisample resolve: the objects were drawn with SAMPLES samples per pixel over the seabed's
// depth, the seabed once per pixel. Each uncovered sample shows the seabed (or the veiling light
// where nothing was drawn); alpha gets the nearest object sample's z-depth, else the seabed's.
uniform sampler2DMS u_samples;
uniform sampler2D u_seabed;
uniform vec3 u_b_inf;
out vec4 f_radiance;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 ground = texelFetch(u_seabed, p, 0);
    vec3 behind = ground.a > 0.0 ? ground.rgb : u_b_inf;
    vec3 acc = vec3(0.0);
    float z = 1e30;
    for (int k = 0; k < SAMPLES; ++k) {
        vec4 t = texelFetch(u_samples, p, k);
        acc += t.a > 0.0 ? t.rgb : behind;
        z = t.a > 0.0 ? min(z, t.a) : z;
    }
    f_radiance = vec4(acc / float(SAMPLES), z < 1e30 ? z : ground.a);
}
