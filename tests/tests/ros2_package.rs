//! The ROS 2 package around `pushsense-ros2` (ros2/package.xml, launch/, config/): the
//! manifest names the crate's package and version with the `ament_cargo` build type, and the
//! launch file, run on the shipped parameters file, starts every process with flags its
//! binary accepts (so the YAML, the launch file and the command lines cannot drift apart).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use pushsense_tools::proc::binary;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn package_xml() -> String {
    std::fs::read_to_string(workspace().join("ros2/package.xml")).unwrap()
}

fn element<'a>(xml: &'a str, tag: &str) -> &'a str {
    let open = format!("<{tag}>");
    let start = xml.find(&open).unwrap_or_else(|| panic!("no <{tag}>")) + open.len();
    let end = start + xml[start..].find(&format!("</{tag}>")).unwrap();
    xml[start..end].trim()
}

#[test]
fn the_manifest_is_format_3_and_names_the_crate() {
    let xml = package_xml();
    assert!(xml.contains(r#"<package format="3">"#));
    let cargo = std::fs::read_to_string(workspace().join("ros2/Cargo.toml")).unwrap();
    assert!(cargo.contains(&format!("name = \"{}\"", element(&xml, "name"))));
    assert_eq!(element(&xml, "version"), env!("CARGO_PKG_VERSION"));
    assert_eq!(element(&xml, "build_type"), "ament_cargo");
    for dep in ["geometry_msgs", "diagnostic_msgs", "launch", "launch_ros"] {
        assert!(
            xml.contains(&format!("<exec_depend>{dep}</exec_depend>")),
            "{dep}"
        );
    }
}

/// The launch file's command lines for the shipped parameters (every optional process on),
/// computed by the launch file's own code with the peers' python (it has PyYAML).
fn launch_commands(bin_dir: &Path) -> Vec<Vec<String>> {
    let python = Command::new(workspace().join("scripts/ros2-peers.sh"))
        .stderr(Stdio::inherit())
        .output()
        .unwrap();
    assert!(python.status.success(), "scripts/ros2-peers.sh failed");
    let python = String::from_utf8(python.stdout).unwrap();
    let script = r#"
import importlib.util, json, sys
spec = importlib.util.spec_from_file_location("launch_file", sys.argv[1])
m = importlib.util.module_from_spec(spec)
spec.loader.exec_module(m)
print(json.dumps(m.commands(m.load(sys.argv[2]), sys.argv[3], controller=True, bridge=True)))
"#;
    let out = Command::new(python.trim())
        .args(["-c", script])
        .arg(workspace().join("ros2/launch/pushsense.launch.py"))
        .arg(workspace().join("ros2/config/pushsense.yaml"))
        .arg(bin_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn the_launch_file_starts_every_process_with_flags_it_accepts() {
    let bins = [
        ("pushsense-bridge", "pushsense-bridge"),
        ("pushsense-runtime", "pushsense-runtime"),
        ("pushsense-controller", "pushsense-controller"),
        ("pushsense-ros2", "pushsense-ros2"),
    ];
    let paths: Vec<PathBuf> = bins.iter().map(|(p, b)| binary(p, b).unwrap()).collect();
    let bin_dir = paths[0].parent().unwrap();
    let commands = launch_commands(bin_dir);
    let started: Vec<&str> = commands
        .iter()
        .map(|c| Path::new(&c[0]).file_name().unwrap().to_str().unwrap())
        .collect();
    assert_eq!(started, bins.map(|(_, b)| b), "start order");
    for c in &commands {
        assert!(
            c.windows(2).any(|w| w == ["--domain", "pushsense"]),
            "common flags: {c:?}"
        );
        // clap refuses an unknown flag before it prints the help: exit 0 means every flag
        // of the parameters file exists.
        let out = Command::new(&c[0])
            .args(&c[1..])
            .arg("--help")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{c:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let ros2 = commands.last().unwrap();
    for flag in ["--cmd-vel-out", "--rate", "--frame-id"] {
        assert!(ros2.iter().any(|a| a == flag), "{flag} in {ros2:?}");
    }
}
