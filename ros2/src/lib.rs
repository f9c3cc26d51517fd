//! pushsense on ROS 2: the messages ([`msgs`]), what is published and how ([`convert`]), and
//! the estimator's diagnostics ([`health`]). The `pushsense-ros2` process (src/main.rs)
//! bridges iceoryx2 and ROS 2 with them; README.md documents topics, QoS and the package.

pub mod convert;
pub mod health;
pub mod msgs;

/// Why a topic name was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicError {
    /// The name as given.
    pub topic: String,
    /// What is wrong with it.
    pub reason: String,
}

impl core::fmt::Display for TopicError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "topic '{}': {}", self.topic, self.reason)
    }
}

impl core::error::Error for TopicError {}

/// Resolves a ROS topic name as rcl does: `~/x` is private to the node (`<namespace>/<node>/x`),
/// `/x` absolute, `x` relative to the node's namespace.
pub fn resolve_topic(
    topic: &str,
    namespace: &str,
    node: &str,
) -> Result<ros2_client::Name, TopicError> {
    let expanded = match topic.strip_prefix("~/") {
        Some(rest) => format!("{}/{node}/{rest}", namespace.trim_end_matches('/')),
        None => topic.to_owned(),
    };
    ros2_client::Name::parse(&expanded).map_err(|e| TopicError {
        topic: topic.to_owned(),
        reason: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn private_absolute_and_relative_names_resolve_as_in_rcl() {
        let node = ros2_client::NodeName::new("/", "pushsense").unwrap();
        let dds = |t: &str, ns: &str| {
            resolve_topic(t, ns, "pushsense")
                .unwrap()
                .to_dds_name("rt", &node, "")
        };
        assert_eq!(dds("~/wrench", "/"), "rt/pushsense/wrench");
        assert_eq!(dds("~/wrench", "/robot1"), "rt/robot1/pushsense/wrench");
        assert_eq!(dds("/cmd_vel", "/"), "rt/cmd_vel");
        let e = resolve_topic("/bad name", "/", "pushsense").unwrap_err();
        assert!(e.to_string().starts_with("topic '/bad name': "), "{e}");
    }
}
