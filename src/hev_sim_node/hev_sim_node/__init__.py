"""Exact powertrain model of the two-planetary-gear HEV and its plant node."""
