"""The mission-planning REST API."""
