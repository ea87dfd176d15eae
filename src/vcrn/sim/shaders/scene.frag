// Radiance of one surface fragment: albedo times the interpolated light gain plus backscatter.
// render_gl.py prepends #version and seabed.glsl, and for the seabed TEXTURED. An object colour
// below zero codes a textured part (objects.textured): the silted seabed texture times the tint.
in vec3 v_world;
in vec3 v_colour;
in vec3 v_gain;
in vec3 v_backscatter;
in float v_z;
out vec4 f_radiance;  // rgb: radiance after the water; a: z-depth (0 where nothing was drawn)

void main() {
#ifdef TEXTURED
    vec3 albedo = seabed_albedo(v_world.xy);
#else
    vec3 albedo = v_colour.r < 0.0 ? -v_colour * silted_albedo(v_world.xy) : v_colour;
#endif
    f_radiance = vec4(albedo * v_gain + v_backscatter, v_z);
}
