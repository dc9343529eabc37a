"""Perception: sonar obstacle detection (and, with the next issues, the camera's waterline)."""
