"""The local stack that keeps the boat safe on each leg: its modes (`autonomy`), the legs it
steers along, the hull's footprint and the pose it steers on."""
