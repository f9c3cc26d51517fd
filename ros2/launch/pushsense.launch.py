"""Starts pushsense on a robot: the estimator (pushsense-runtime), the compliance controller
(pushsense-controller), the ROS 2 node (pushsense-ros2) and, for a real drive, the bridge
(pushsense-bridge), each with its section of the parameters file (config/pushsense.yaml).

    ros2 launch pushsense-ros2 pushsense.launch.py                 # simulated or bridged samples
    ros2 launch pushsense-ros2 pushsense.launch.py bridge:=true    # start the CAN bridge too
    ros2 launch pushsense-ros2 pushsense.launch.py params_file:=/etc/pushsense.yaml bin_dir:=/opt/pushsense/bin

Launch arguments: params_file (default: this package's config/pushsense.yaml), bin_dir (where
the pushsense binaries are; default: this package's lib directory, which holds
pushsense-ros2), controller (true), bridge (false).
"""

import os

# Section of the parameters file, binary, subcommand (None: the section's `subcommand` key).
PROCESSES = [
    ("bridge", "pushsense-bridge", None),
    ("runtime", "pushsense-runtime", "run"),
    ("controller", "pushsense-controller", "run"),
    ("ros2", "pushsense-ros2", "run"),
]


def flags(section):
    """A section of the parameters file as command-line flags."""
    out = []
    for key, value in section.items():
        if value is None or value is False:
            continue
        out.append("--" + key)
        if value is not True:
            out.append(str(value))
    return out


def commands(params, bin_dir, controller=True, bridge=False):
    """The command line of every process to start, in start order."""
    common = params.get("common") or {}
    wanted = {"bridge": bridge, "controller": controller}
    out = []
    for section, binary, subcommand in PROCESSES:
        if not wanted.get(section, True):
            continue
        keys = dict(params.get(section) or {})
        sub = subcommand or keys.pop("subcommand")
        out.append([os.path.join(bin_dir, binary), sub] + flags(common) + flags(keys))
    return out


def load(path):
    import yaml

    with open(path, encoding="utf-8") as f:
        params = yaml.safe_load(f)
    if not isinstance(params, dict):
        raise ValueError(f"{path}: expected a mapping of sections")
    unknown = set(params) - {"common"} - {p[0] for p in PROCESSES}
    if unknown:
        raise ValueError(f"{path}: unknown sections {sorted(unknown)}")
    return params


def _truthy(text):
    return text.strip().lower() in ("1", "true", "yes", "on")


def _processes(context):
    from launch.actions import ExecuteProcess
    from launch.substitutions import LaunchConfiguration

    def arg(name):
        return LaunchConfiguration(name).perform(context)

    cmds = commands(
        load(arg("params_file")),
        arg("bin_dir"),
        controller=_truthy(arg("controller")),
        bridge=_truthy(arg("bridge")),
    )
    return [
        ExecuteProcess(cmd=cmd, name=os.path.basename(cmd[0]), output="screen",
                       sigterm_timeout="5")
        for cmd in cmds
    ]


def generate_launch_description():
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    share = get_package_share_directory("pushsense-ros2")
    lib = os.path.join(get_package_prefix("pushsense-ros2"), "lib", "pushsense-ros2")
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "params_file", default_value=os.path.join(share, "config", "pushsense.yaml")
            ),
            DeclareLaunchArgument("bin_dir", default_value=lib),
            DeclareLaunchArgument("controller", default_value="true"),
            DeclareLaunchArgument("bridge", default_value="false"),
            OpaqueFunction(function=_processes),
        ]
    )
