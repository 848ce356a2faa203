"""cadenet_quality."""
