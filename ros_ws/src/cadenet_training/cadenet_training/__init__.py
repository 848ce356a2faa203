"""Offline training of the experience stream: seed_sed, DAWN embeddings, the weather classifier's training."""
