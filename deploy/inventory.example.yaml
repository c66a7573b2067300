# A fleet inventory: render every machine's configuration with
#   triform deploy render deploy/inventory.example.yaml --out deploy/out
# then make the certificates with deploy/out/make-certs.sh and copy deploy/out/<machine>/ and the certificates
# to each machine (see deploy/README.md).
fleet: ../configs/fleets/exp1-square-line.yaml   # formation, start poses, limits; robots matched by name
base:
  host: base.local        # how robots reach the base station's router; goes into the router's certificate
  port: 7447
paths:                    # the same layout on every machine
  config: /etc/triform
  certs: /etc/triform/certs
  triform: /opt/triform/bin/triform
# sites:                 # further machines with a router of their own (see deploy/README.md); robots join with site: NAME
#   - {name: lab2, host: lab2.local, port: 7447}
# site_links: chain       # or mesh
robots:
  # Humble robot with zenoh-bridge-ros2dds; its agent and bridge run on the base station.
  - {name: tb3_0, host: tb3-0.local, distro: humble, model: waffle_pi, backend: ros2dds, ros_domain_id: 30, runs: base}
  # Jazzy robot with rmw_zenoh_cpp; triform installed on the robot itself, its agent and bridge connected to the
  # robot's own rmw_zenohd (loopback port local_port, default 7447), so the bridge still stops it if the base is lost.
  - {name: tb3_1, host: tb3-1.local, distro: jazzy, model: waffle_pi, backend: rmw_zenoh, ros_domain_id: 31, runs: robot}
  # Stock Jazzy robot, no Zenoh at all: plain DDS from the base station on the robot's LAN.
  - {name: tb3_2, host: tb3-2.local, distro: jazzy, model: waffle_pi, backend: dds, ros_domain_id: 32, runs: base}
  # Stock Humble robot over plain DDS. Any robot may add `together: true`: its agent and bridge as one process
  # (triform-robot@), about half a millisecond less per command.
  - {name: tb3_3, host: tb3-3.local, distro: humble, model: waffle_pi, backend: dds, ros_domain_id: 33, runs: base}
