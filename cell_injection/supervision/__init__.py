"""supervision layer."""
