"""Object recognition: finding an SPS object from its 3D feature-point model in a stereo pair."""
