"""The CAPE filter implementations; use them through :mod:`cadenet_quality.cape`."""
