"""Sentinel-2 L2A scenes: STAC search, windowed reads onto a UTM grid, masking, cache."""
