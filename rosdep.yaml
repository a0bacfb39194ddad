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
