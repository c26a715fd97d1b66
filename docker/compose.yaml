# One container per node on a private network; the recorder writes into ./bags.
# Usage (from the repository root): docker compose -f docker/compose.yaml up --build
x-node: &node
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: keyhole-targeting:latest
  networks: [cell]
  environment:
    ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-0}"
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
  # Fast DDS shared memory does not cross containers; UDP on the cell network does.
  ipc: private
  init: true
  stop_signal: SIGINT
  stop_grace_period: 15s

services:
  lwr_sim:
    <<: *node
    command: ["lwr_sim", "lwr_sim", "--ros-args", "--params-file",
              "ros_ws/src/targeting_bringup/config/default.yaml"]
  tracker_sim:
    <<: *node
    command: ["tracker_sim", "tracker_sim", "--ros-args", "--params-file",
              "ros_ws/src/targeting_bringup/config/default.yaml"]
  calibration:
    <<: *node
    command: ["calibration", "calibration", "--ros-args", "--params-file",
              "ros_ws/src/targeting_bringup/config/default.yaml"]
  targeting:
    <<: *node
    command: ["targeting_core", "targeting", "--ros-args", "--params-file",
              "ros_ws/src/targeting_bringup/config/default.yaml"]
  registration:
    <<: *node
    command: ["registration", "registration", "--ros-args", "--params-file",
              "ros_ws/src/targeting_bringup/config/default.yaml"]
  recorder:
    <<: *node
    command: ["targeting_bag", "recorder", "--ros-args", "--params-file",
              "ros_ws/src/targeting_bringup/config/default.yaml", "-p", "output:=/bags/compose"]
    volumes:
      - ../bags:/bags

networks:
  cell:
    driver: bridge
