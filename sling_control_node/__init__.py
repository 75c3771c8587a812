"""The controller node: the scheduled scenario's open-loop laws from the core."""
