"""The boat's processes, one module each: the Atom PC (`atom`), the Jetson (`jetson`), the
field laptop (`laptop`) and the Atom's executor on a simulated boat (`simulated`)."""
