"""sim2d: a light, deterministic 2D traffic simulator on OSM-derived lane graphs."""
