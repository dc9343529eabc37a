"""Voyageur: mission planning and onboard autonomy for lake-sampling robot boats."""

__version__ = "0.1.0"
