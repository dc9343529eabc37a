"""Stochastic lake graphs from water probability: pinch points, windy edges, smoothed paths."""
