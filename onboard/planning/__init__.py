"""Local planning: the Lateral BIT* planner in curvilinear coordinates along the global path."""
