"""sling_supervisor_node: mission phases and tension limits from the measured state."""
