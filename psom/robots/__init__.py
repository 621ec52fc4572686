"""Robot demos of the PSOM: the hydraulic finger and the redundant arm."""
