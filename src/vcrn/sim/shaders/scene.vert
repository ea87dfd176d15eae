// Geometry (SPS frame) -> clip space, with the lighting and water evaluated per vertex:
// the GLSL twin of water.vertex_light(). render_gl.py prepends #version and N_LAMPS.
uniform mat4 u_clip_sps;  // projection @ T_view_sps
uniform mat4 u_cam_sps;   // T_view_sps: for the linear z-depth
uniform vec3 u_sun;
uniform float u_ambient;
uniform float u_sun_power;
uniform float u_lamp_power;
uniform float u_exposure;
uniform vec3 u_lamp_pos[N_LAMPS];
uniform vec3 u_lamp_axis;
uniform vec3 u_beta_d;
uniform vec3 u_beta_b;
uniform vec3 u_b_inf;
uniform vec3 u_view_centre;
in vec3 a_position;
in vec3 a_normal;
in vec3 a_colour;
out vec3 v_world;
out vec3 v_colour;
out vec3 v_gain;         // radiance per unit albedo, after the water
out vec3 v_backscatter;  // veiling light added along the line of sight
out float v_z;

void main() {
    vec3 n = a_normal;
    vec3 irradiance = vec3(u_ambient + u_sun_power * max(dot(n, u_sun), 0.0));
    for (int k = 0; k < N_LAMPS; ++k) {
        vec3 to_lamp = u_lamp_pos[k] - a_position;
        float d2 = dot(to_lamp, to_lamp);
        float d = sqrt(d2);
        vec3 l = to_lamp / d;
        float cone = max(-dot(l, u_lamp_axis), 0.0);
        cone *= cone;  // LAMP_CONE = 2: cos^2 falloff from the lamp axis
        irradiance += (u_lamp_power * cone * max(dot(n, l), 0.0) / d2) * exp(-u_beta_d * d);
    }
    float r = length(a_position - u_view_centre);
    v_gain = irradiance * u_exposure * exp(-u_beta_d * r);
    v_backscatter = u_b_inf * (1.0 - exp(-u_beta_b * r));
    v_world = a_position;
    v_colour = a_colour;
    v_z = (u_cam_sps * vec4(a_position, 1.0)).z;
    gl_Position = u_clip_sps * vec4(a_position, 1.0);
}
