"""Figures and written reports, above plant/ (numerics) and cosim/ (runs): the only package that writes them."""
