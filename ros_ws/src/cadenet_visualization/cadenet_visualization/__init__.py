"""Live views of the CADENet graph: the track overlay and the Foxglove bridge."""
