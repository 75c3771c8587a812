"""The sling graph as processes: ROS domains and their locks, the node
executables and their parameters, start, readiness, the graph watcher, the drain
of the recorder, and stop. `sling run`, the tests and the benches use it; it
prints nothing."""
