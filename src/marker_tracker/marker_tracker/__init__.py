"""Marker tracker: detection, labelling and 2D/3D tracking of the skin markers."""
