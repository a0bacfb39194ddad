"""The package's command-line tools, one module per command (`ros2 run marker_tracker
NAME` or `python -m marker_tracker.commands.NAME`): argument parsing and messages only,
the work is done by the core modules they call."""
