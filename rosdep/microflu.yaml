# rosdep keys the ROS database (rosdistro rosdep/python.yaml) does not have yet, as pip
# packages like its own "*-pip" keys.  Add this file as a rosdep source once:
#   echo "yaml file://$PWD/rosdep/microflu.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-microflu.list
#   rosdep update && rosdep install --from-paths ros2_ws/src --ignore-src -y
python3-osqp-pip:
  debian:
    pip:
      packages: [osqp]
  ubuntu:
    pip:
      packages: [osqp]
python3-daqp-pip:
  debian:
    pip:
      packages: [daqp]
  ubuntu:
    pip:
      packages: [daqp]
