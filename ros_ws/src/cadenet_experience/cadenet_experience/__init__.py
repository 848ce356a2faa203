"""cadenet_experience."""
