"""Areas (named lakes) with their imagery runs, overlays and missions."""
