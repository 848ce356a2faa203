"""CADENet safety stream (the paper's Thread S): YOLO11n on the newest frame, never waiting."""
