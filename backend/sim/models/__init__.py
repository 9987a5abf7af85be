"""MJCF models of the two seed devices, written here and parameterised per patient."""
