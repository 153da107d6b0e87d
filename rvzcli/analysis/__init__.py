"""Linear closed loops, pole placement, LQR design, stability reports."""
