// Radiance of one surface fragment: albedo times the interpolated light gain plus backscatter.
// render_gl.py prepends #version and, for the seabed (SEABED) and the objects' textured parts
// (SILTED), seabed.glsl. A textured part's colour is minus its tint (objects.textured): the
// silted seabed texture times the tint.
in vec3 v_world;
in vec3 v_colour;
in vec3 v_gain;
in vec3 v_backscatter;
in float v_z;
out vec4 f_radiance;  // rgb: radiance after the water; a: z-depth (0 where nothing was drawn)

void main() {
#if defined(SEABED)
    vec3 albedo = surface_albedo(v_world.xy);
#elif defined(SILTED)
    vec3 albedo = -v_colour * silted_albedo(v_world.xy);
#else
    vec3 albedo = v_colour;
#endif
    f_radiance = vec4(albedo * v_gain + v_backscatter, v_z);
}
