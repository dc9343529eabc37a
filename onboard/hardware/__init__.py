"""Adapters from the boat's devices to the interfaces the local stack consumes."""
