"""The package's command-line tools, one module per command (`ros2 run biomech_pipeline
NAME` or `python -m biomech_pipeline.commands.NAME`): argument parsing and messages only,
the work is done by the core modules they call."""
