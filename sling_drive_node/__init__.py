"""The motor drivers node: a rig file's CAN drives behind the sling's driver interface."""
