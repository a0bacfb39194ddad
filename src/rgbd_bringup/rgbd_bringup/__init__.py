"""The node graph defined once (`graph`), brought up without `ros2 launch` (`bringup`)
or by the launch files of a full Jazzy install (launch/), with the Fast DDS profiles
(config/)."""
