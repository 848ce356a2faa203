"""Offline: the DAWN reader and detection scoring (cadenet_datasets.dawn, cadenet_datasets.scoring)."""
