// Multisample resolve in the edge tiles: the painted objects were drawn there with SAMPLES
// samples per pixel (their z in alpha; a depth sample below the far plane, to which the tiles were
// opened, marks a sample drawn in this view), the seabed and textured parts once per pixel into
// u_seabed, the radiance target this pass writes: each fragment reads its own pixel before it
// overwrites it (the tiles are disjoint, and render_gl.py puts a texture barrier before). A
// sample shows the object where one covers it in front of the seabed's z at that pixel, else the
// seabed (or the veiling light the seabed target was cleared to, where nothing was drawn); alpha
// gets the nearest shown object sample's z, else the seabed's.
uniform sampler2DMS u_samples;
uniform sampler2DMS u_sample_depth;
uniform sampler2D u_seabed;
out vec4 f_radiance;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec4 ground = texelFetch(u_seabed, p, 0);
    vec3 behind = ground.rgb;
    float ground_z = ground.a > 0.0 ? ground.a : 1e30;
    vec3 acc = vec3(0.0);
    float z = 1e30;
    for (int k = 0; k < SAMPLES; ++k) {
        vec4 t = texelFetch(u_samples, p, k);
        bool front = texelFetch(u_sample_depth, p, k).r < 1.0 && t.a < ground_z;
        acc += front ? t.rgb : behind;
        z = front ? min(z, t.a) : z;
    }
    f_radiance = vec4(acc / float(SAMPLES), z < 1e30 ? z : ground.a);
}
