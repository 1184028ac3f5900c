"""catomnav: learned local navigation for 3D Catoms, with every message counted."""

__version__ = "0.1.0"
