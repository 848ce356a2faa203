"""Running the CADENet graph."""
