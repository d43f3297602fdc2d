"""treadmap."""
