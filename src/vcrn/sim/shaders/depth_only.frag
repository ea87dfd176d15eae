// Depth only (tiles.vert's u_depth): drawn with the colour writes masked.
void main() {
}
