"""Mapping: the boat-centred occupancy grid fused from camera and sonar."""
