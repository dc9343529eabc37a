"""What the mission server and the boat share: the PCCTP model and solver, schemas, geodesy."""
