//! A live velocity command's lifetime: the newest finite [`VelocityCommand`] holds for
//! [`CMD_VEL_TIMEOUT_NS`]; after that, with nothing newer, the command ramps to a stop at
//! [`STOP_DECEL_M_S2`] and [`STOP_DECEL_RAD_S2`] — from the largest accepted speed (4 m/s)
//! and yaw rate (3 rad/s) the robot is commanded to standstill at most 4.2 s after the last
//! command. Commands that are not finite are ignored (and counted); finite ones are limited to
//! those bounds (speed magnitude and |yaw rate|).

use pushsense_shared::robot::PlatformVelocity;

use crate::robot::scenario::{MAX_SPEED_M_S, MAX_YAW_RATE_RAD_S};
use pushsense_shared::{CMD_VEL_TIMEOUT_NS, VelocityCommand};

/// Deceleration of a stale command's speed, m/s².
pub const STOP_DECEL_M_S2: f64 = 1.0;
/// Deceleration of a stale command's yaw rate, rad/s².
pub const STOP_DECEL_RAD_S2: f64 = 1.5;

/// The command in force, from live commands and the time (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct CommandHold {
    command: PlatformVelocity,
    last_ns: Option<u64>,
    updated_ns: u64,
    /// Commands refused because a component was not finite.
    pub rejected: u64,
}

impl CommandHold {
    /// Takes a newly received command (the newest of a batch last).
    pub fn receive(&mut self, cmd: &VelocityCommand, now_ns: u64) {
        if !cmd.is_finite() {
            self.rejected += 1;
            return;
        }
        let (vx, vy) = (f64::from(cmd.vel_x_m_s), f64::from(cmd.vel_y_m_s));
        let k = (MAX_SPEED_M_S / vx.hypot(vy)).min(1.0);
        self.command = PlatformVelocity {
            vel_x_m_s: k * vx,
            vel_y_m_s: k * vy,
            yaw_rate_rad_s: f64::from(cmd.yaw_rate_rad_s)
                .clamp(-MAX_YAW_RATE_RAD_S, MAX_YAW_RATE_RAD_S),
        };
        self.last_ns = Some(now_ns);
        self.updated_ns = now_ns;
    }

    /// The command in force at `now_ns` (zero before the first command).
    pub fn at(&mut self, now_ns: u64) -> PlatformVelocity {
        let Some(last) = self.last_ns else {
            return PlatformVelocity::default();
        };
        let stale_from = last + CMD_VEL_TIMEOUT_NS;
        if now_ns > stale_from {
            let dt = (now_ns - self.updated_ns.max(stale_from)) as f64 * 1e-9;
            let c = &mut self.command;
            let speed = c.vel_x_m_s.hypot(c.vel_y_m_s);
            if speed > 0.0 {
                let k = (speed - STOP_DECEL_M_S2 * dt).max(0.0) / speed;
                c.vel_x_m_s *= k;
                c.vel_y_m_s *= k;
            }
            let w = c.yaw_rate_rad_s;
            c.yaw_rate_rad_s = w.signum() * (w.abs() - STOP_DECEL_RAD_S2 * dt).max(0.0);
            self.updated_ns = now_ns;
        }
        self.command
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(vx: f32, w: f32) -> VelocityCommand {
        VelocityCommand {
            vel_x_m_s: vx,
            yaw_rate_rad_s: w,
            ..VelocityCommand::default()
        }
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn a_command_holds_then_ramps_to_a_stop() {
        let mut h = CommandHold::default();
        assert_eq!(h.at(0), PlatformVelocity::default());
        h.receive(&cmd(2.0, 1.0), 1000 * MS);
        assert_eq!(h.at(1100 * MS).vel_x_m_s, 2.0);
        assert_eq!(h.at(1200 * MS).vel_x_m_s, 2.0, "held up to the timeout");
        // 0.5 s into the stale time: 2 − 0.5·1 m/s, 1 − 0.5·1.5 rad/s.
        let c = h.at(1700 * MS);
        assert!((c.vel_x_m_s - 1.5).abs() < 1e-9 && (c.yaw_rate_rad_s - 0.25).abs() < 1e-9);
        let c = h.at(3300 * MS);
        assert_eq!(
            (c.vel_x_m_s, c.yaw_rate_rad_s),
            (0.0, 0.0),
            "stopped after 2.2 s"
        );
        // A new command takes over at once.
        h.receive(&cmd(-1.0, 0.0), 3400 * MS);
        assert_eq!(h.at(3401 * MS).vel_x_m_s, -1.0);
    }

    #[test]
    fn non_finite_commands_are_ignored() {
        let mut h = CommandHold::default();
        h.receive(&cmd(1.0, 0.0), 0);
        h.receive(&cmd(f32::NAN, 0.0), MS);
        h.receive(&cmd(f32::INFINITY, 0.0), 2 * MS);
        assert_eq!(h.at(3 * MS).vel_x_m_s, 1.0);
        assert_eq!(h.rejected, 2);
        // Finite but out of bounds: limited to 4 m/s and 3 rad/s.
        h.receive(&cmd(1e30, -50.0), 4 * MS);
        let c = h.at(4 * MS);
        assert_eq!((c.vel_x_m_s, c.yaw_rate_rad_s), (4.0, -3.0));
    }
}
