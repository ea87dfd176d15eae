// One rectangle per instance (edge_tiles.py) at window depth u_depth (0 near, 1 far).
uniform vec2 u_window;  // image width, height in pixels
uniform float u_depth;
in vec4 a_rect;         // x, y, width, height in window pixels

void main() {
    vec2 corner = vec2(float(gl_VertexID & 1), float((gl_VertexID >> 1) & 1));
    vec2 p = (a_rect.xy + corner * a_rect.zw) / u_window * 2.0 - 1.0;
    gl_Position = vec4(p, 2.0 * u_depth - 1.0, 1.0);
}
