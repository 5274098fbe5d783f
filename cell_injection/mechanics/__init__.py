"""mechanics layer."""
