"""The package's command-line tool (`ros2 run rgbd_bringup bringup` or
`python -m rgbd_bringup.commands.bringup`): argument parsing and messages only; the
processes are run by `rgbd_bringup.supervisor` from `rgbd_bringup.graph`."""
