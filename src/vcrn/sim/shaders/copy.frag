// One texel of u_source per fragment, unfiltered: the edge tiles of pass 1, for the resolve.
uniform sampler2D u_source;
out vec4 f_colour;

void main() {
    f_colour = texelFetch(u_source, ivec2(gl_FragCoord.xy), 0);
}
