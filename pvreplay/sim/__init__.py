"""Scene renderer and flight simulator behind ``pvreplay simulate``."""
