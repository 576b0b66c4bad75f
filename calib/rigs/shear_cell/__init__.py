"""The FT4 rotational shear cell: a bladed head pre-shears and shears the bed at set normal
stresses."""
