"""vcrn: AUV navigation from stereo video with a virtual coordinate reference network."""

__version__ = "0.1.0"
