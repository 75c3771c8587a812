"""The simulator node: the core's plant behind the sling's driver interface."""
