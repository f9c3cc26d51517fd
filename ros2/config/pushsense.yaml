# The pushsense processes started by launch/pushsense.launch.py, one section each. A section's
# keys are that process's command-line flags, documented by `<binary> <subcommand> --help`:
# `key: value` becomes `--key value`, `key: true` becomes `--key`, `false` or `null` leaves
# the flag out. `common` goes to every process. tests/tests/ros2_package.rs checks that every
# binary accepts the flags of this file.
common:
  domain: pushsense # the iceoryx2 domain of this robot's processes
  drive: robot0 # the robot id in the service names (pushsense/robot0/force, …)

# pushsense-runtime run: the estimator.
runtime:
  estimator: lstm # lstm (the shipped robot model), platform (the platform observer)
  robot-mass-kg: 80 # the robot with its payload, kg (the robot model needs it)
  stats-s: 10
  lock-memory: false # true: lock the process's memory (needs CAP_IPC_LOCK or root)

# pushsense-controller run: the compliance controller (omit with controller:=false).
controller:
  rate-hz: 1000
  config: null # a parameter file (controller/config/default.toml); null: the reference values

# pushsense-ros2 run: the ROS 2 side.
ros2:
  node-name: pushsense
  namespace: /
  wrench-topic: ~/wrench # /pushsense/wrench
  frame-id: base_link
  rate: 100 # wrench messages per second (null: every estimate, 1 kHz)
  batch-ms: null # forward on a clock of this period, ms (null: woken by each estimate; 2 halves the CPU at 1 kHz)
  diagnostics-topic: /diagnostics
  estimator: lstm # reported in the diagnostics: keep it equal to runtime.estimator
  cmd-vel-out: true # the controller's commands on /cmd_vel for the base driver
  cmd-vel-topic: /cmd_vel
  cmd-vel-rate: 50
  imu-in: false # true: the robot's sensor_msgs/Imu on imu-topic to pushsense/<robot>/imu (for bridge --imu)
  imu-topic: /imu
  force-sensor-in: false # true: a force sensor's WrenchStamped on force-sensor-topic to pushsense/<robot>/force_sensor (for bridge --force-sensor)
  force-sensor-topic: /force_sensor

# pushsense-bridge: the real drive (started with bridge:=true); its subcommand and arguments.
# A swerve robot instead: `robot: <its robot file>` (bridge/config/robot.toml) and `imu: true`
# (with ros2.imu-in: true; `force-sensor: true` with ros2.force-sensor-in to record it) in place
# of protocol and node.
bridge:
  subcommand: can
  iface: can0
  protocol: odrive
  node: 3
