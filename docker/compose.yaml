# Two services: the simulated PX4-style vehicle and the onboard graph, as on a real UAV where
# the autopilot and the onboard computer are separate hosts linked by MAVLink over UDP.
#   docker compose -f docker/compose.yaml up --build
name: risouav
services:
  vehicle:
    build: {context: .., dockerfile: docker/Dockerfile}
    image: risouav:latest
    command: ["risouav_sim", "--connection", "udpout:onboard:14540", "--scenario",
              "/opt/risouav/maps/dense_urban"]
    networks: [uav]
  onboard:
    image: risouav:latest
    depends_on: [vehicle]
    environment:
      ROS_DOMAIN_ID: "42"
      ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
    command: ["risouav", "mission", "/opt/risouav/maps/dense_urban", "--external-vehicle",
              "--connection", "udpin:0.0.0.0:14540", "--out", "/opt/risouav/out/mission"]
    volumes: ["./out:/opt/risouav/out"]
    networks: [uav]
networks:
  uav: {}
