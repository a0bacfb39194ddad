# rosdep keys of this workspace's Python dependencies that the public rosdep
# database does not define (installed with pip). On a full Jazzy install:
#   echo "yaml file://$PWD/rosdep.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-rgbd-upper-limb.list
#   rosdep update && rosdep install --from-paths src --ignore-src -y
python3-rosbags-pip:
  debian:
    pip:
      packages: [rosbags]
  ubuntu:
    pip:
      packages: [rosbags]
python3-biorbd-pip:
  debian:
    pip:
      packages: [biorbd]
  ubuntu:
    pip:
      packages: [biorbd]
python3-biobuddy-pip:
  debian:
    pip:
      packages: [biobuddy]
  ubuntu:
    pip:
      packages: [biobuddy]
python3-daqp-pip:
  debian:
    pip:
      packages: [daqp]
  ubuntu:
    pip:
      packages: [daqp]
python3-osqp-pip:
  debian:
    pip:
      packages: [osqp]
  ubuntu:
    pip:
      packages: [osqp]
python3-quadprog-pip:
  debian:
    pip:
      packages: [quadprog]
  ubuntu:
    pip:
      packages: [quadprog]
python3-ezc3d-pip:
  debian:
    pip:
      packages: [ezc3d]
  ubuntu:
    pip:
      packages: [ezc3d]
python3-pyrealsense2-pip:
  debian:
    pip:
      packages: [pyrealsense2]
  ubuntu:
    pip:
      packages: [pyrealsense2]
python3-opensim-pip:
  debian:
    pip:
      packages: [opensim]
  ubuntu:
    pip:
      packages: [opensim]
python3-foxglove-sdk-pip:
  debian:
    pip:
      packages: [foxglove-sdk]
  ubuntu:
    pip:
      packages: [foxglove-sdk]
python3-websockets-pip:  # websockets >= 11 (its sync client); Ubuntu 24.04's is 10.4
  debian:
    pip:
      packages: [websockets]
  ubuntu:
    pip:
      packages: [websockets]
python3-protobuf-pip:  # protobuf >= 4.21 (message_factory.GetMessageClass); Ubuntu's is 3.21
  debian:
    pip:
      packages: [protobuf]
  ubuntu:
    pip:
      packages: [protobuf]
