"""The boat's runtime: policy executor, perception, mapping, local planning and control."""
