"""The package's command-line tools, one module per command (`ros2 run rgbd_camera NAME`
or `python -m rgbd_camera.commands.NAME`): argument parsing and messages only, the work
is done by the core modules they call."""
