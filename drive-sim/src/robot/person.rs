//! A person's hand on the robot ([`Person`]): the walk the person wants to make and the arm —
//! a spring-damper — that turns the difference between where the hand wants to be and where
//! the handle is into a force on the robot.
//!
//! When the hand takes hold (the first control period at or after `start_s`) its target is
//! the handle's position and its walking direction is `angle_deg` in the robot frame then;
//! the target then advances at the walking speed along the direction, which turns at
//! `turn_rate_rad_s` while the walk lasts. The force (world frame) is
//! `k · (target − handle) + c · (walking velocity − handle velocity)`, limited to
//! `max_force_n` in magnitude; an open hand (`grip = false`) applies nothing that would pull
//! the handle back along the walking direction. A person does not walk into the robot: the
//! target never runs further ahead of the handle than the arm's reach at the maximum force
//! (`max_force_n / k`) — held there, it moves with the handle until the robot catches up —
//! so a robot that lagged is not chased faster than the walk afterwards. After the walk the
//! target stops and the force fades linearly to 0 over `release_s`.

use pushsense_shared::robot::Person;

/// One person's hand during a run.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Hand {
    person: Person,
    /// Where the hand wants to be (world frame), once it has taken hold.
    target: Option<[f64; 2]>,
    /// The walking direction (world frame, unit).
    direction: [f64; 2],
}

impl Hand {
    /// A hand that has not taken hold yet.
    pub(crate) fn new(person: Person) -> Self {
        Self {
            person,
            target: None,
            direction: [1.0, 0.0],
        }
    }

    /// The point of the robot it holds (robot frame).
    pub(crate) fn point(&self) -> [f64; 2] {
        [self.person.point_x_m, self.person.point_y_m]
    }

    /// The walking speed `tau` seconds into the walk, m/s.
    fn walking_speed(&self, tau: f64) -> f64 {
        let p = &self.person;
        if !(0.0..=p.duration_s).contains(&tau) {
            return 0.0;
        }
        let ramp = if p.ramp_s > 0.0 {
            (tau.min(p.duration_s - tau) / p.ramp_s).clamp(0.0, 1.0)
        } else {
            1.0
        };
        p.speed_m_s * ramp
    }

    /// The hand's force on the robot (world frame) at time `t`, the robot heading `yaw` and
    /// the handle at `handle` moving at `handle_velocity` (world frame); then moves the
    /// hand's target on by `dt`.
    pub(crate) fn force(
        &mut self,
        t: f64,
        dt: f64,
        yaw: f64,
        handle: [f64; 2],
        handle_velocity: [f64; 2],
    ) -> [f64; 2] {
        let p = self.person;
        let tau = t - p.start_s;
        if tau < 0.0 || tau > p.duration_s + p.release_s {
            return [0.0; 2];
        }
        let target = match self.target {
            Some(target) => target,
            None => {
                let (s, c) = (yaw + p.angle_deg.to_radians()).sin_cos();
                self.direction = [c, s];
                handle
            }
        };
        let d = self.direction;
        let speed = self.walking_speed(tau);
        // A person does not walk into the robot: where the arm would hold more than the
        // maximum force, the target stays at that reach and moves with the handle.
        let mut e = [target[0] - handle[0], target[1] - handle[1]];
        let reach = p.max_force_n / p.stiffness_n_per_m;
        let deflection = e[0].hypot(e[1]);
        let mut walk = [speed * d[0], speed * d[1]];
        if deflection > reach {
            e = [e[0] * reach / deflection, e[1] * reach / deflection];
            walk = handle_velocity;
        }
        let mut f = [
            p.stiffness_n_per_m * e[0] + p.damping_n_s_per_m * (walk[0] - handle_velocity[0]),
            p.stiffness_n_per_m * e[1] + p.damping_n_s_per_m * (walk[1] - handle_velocity[1]),
        ];
        let magnitude = f[0].hypot(f[1]);
        if magnitude > p.max_force_n {
            let k = p.max_force_n / magnitude;
            f = [k * f[0], k * f[1]];
        }
        if !p.grip && f[0] * d[0] + f[1] * d[1] < 0.0 {
            f = [0.0; 2];
        }
        if tau > p.duration_s {
            let fade = 1.0 - (tau - p.duration_s) / p.release_s;
            f = [fade * f[0], fade * f[1]];
        }
        self.target = Some([
            handle[0] + e[0] + dt * walk[0],
            handle[1] + e[1] + dt * walk[1],
        ]);
        if tau <= p.duration_s && p.turn_rate_rad_s != 0.0 {
            let (s, c) = (dt * p.turn_rate_rad_s).sin_cos();
            self.direction = [c * d[0] - s * d[1], s * d[0] + c * d[1]];
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walker() -> Person {
        Person {
            start_s: 1.0,
            duration_s: 4.0,
            speed_m_s: 1.0,
            ramp_s: 1.0,
            angle_deg: 90.0,
            turn_rate_rad_s: 0.0,
            max_force_n: 150.0,
            stiffness_n_per_m: 1000.0,
            damping_n_s_per_m: 100.0,
            point_x_m: -0.45,
            point_y_m: 0.0,
            grip: true,
            release_s: 0.2,
        }
    }

    /// Runs `hand` from 0 to `until` s against a handle moving at `handle_velocity(t)` from
    /// the origin; returns every (t, force).
    fn run(
        hand: &mut Hand,
        until: f64,
        handle_velocity: impl Fn(f64) -> [f64; 2],
    ) -> Vec<(f64, [f64; 2])> {
        let dt = 1e-3;
        let mut at = [0.0; 2];
        (0..(until / dt) as usize)
            .map(|k| {
                let t = k as f64 * dt;
                let v = handle_velocity(t);
                let f = hand.force(t, dt, 0.0, at, v);
                at = [at[0] + dt * v[0], at[1] + dt * v[1]];
                (t, f)
            })
            .collect()
    }

    #[test]
    fn a_robot_that_does_not_move_is_pushed_up_to_the_persons_maximum_along_the_walk() {
        let forces = run(&mut Hand::new(walker()), 6.0, |_| [0.0; 2]);
        let before: f64 = forces
            .iter()
            .filter(|(t, _)| *t < 1.0)
            .map(|(_, f)| f[0].abs() + f[1].abs())
            .sum();
        assert_eq!(before, 0.0, "no force before the hand takes hold");
        let (_, f) = forces
            .iter()
            .find(|(t, _)| (*t - 4.0).abs() < 1e-9)
            .unwrap();
        assert!((f[1] - 150.0).abs() < 1e-9 && f[0].abs() < 1e-9, "{f:?}");
        let (_, f) = forces
            .iter()
            .find(|(t, _)| (*t - 5.1).abs() < 1e-9)
            .unwrap();
        assert!(
            (f[1] - 75.0).abs() < 1.0,
            "half faded 0.1 s into a 0.2 s release: {f:?}"
        );
        let after = forces
            .iter()
            .filter(|(t, _)| *t > 5.2 + 1e-9)
            .map(|(_, f)| f[1].abs())
            .fold(0.0, f64::max);
        assert_eq!(after, 0.0, "let go");
    }

    #[test]
    fn a_robot_that_follows_the_walk_feels_only_the_spring_it_started_with() {
        // The handle moves exactly as the person walks: target − handle stays 0.
        let forces = run(&mut Hand::new(walker()), 6.0, |t| [0.0, hand_speed(t)]);
        let largest = forces
            .iter()
            .map(|(_, f)| f[0].hypot(f[1]))
            .fold(0.0, f64::max);
        assert!(largest < 1e-9, "{largest}");
    }

    fn hand_speed(t: f64) -> f64 {
        Hand::new(walker()).walking_speed(t - 1.0)
    }

    #[test]
    fn an_open_hand_only_pushes_and_loses_contact_when_the_robot_runs_ahead() {
        let mut p = walker();
        p.grip = false;
        let ahead = run(&mut Hand::new(p), 5.0, |t| {
            [0.0, if t > 1.0 { 2.0 } else { 0.0 }]
        });
        assert!(ahead.iter().all(|(_, f)| f[0] == 0.0 && f[1] == 0.0));
        // A gripping hand pulls the robot back instead.
        let pulled = run(&mut Hand::new(walker()), 5.0, |t| {
            [0.0, if t > 1.0 { 2.0 } else { 0.0 }]
        });
        assert!(pulled.iter().any(|(_, f)| f[1] < -100.0));
    }

    #[test]
    fn the_walking_direction_turns_at_the_turn_rate() {
        let mut p = walker();
        p.angle_deg = 0.0;
        p.turn_rate_rad_s = std::f64::consts::FRAC_PI_2 / 4.0; // a quarter turn over the walk
        let mut hand = Hand::new(p);
        run(&mut hand, 5.0, |_| [0.0; 2]);
        let d = hand.direction;
        assert!(d[0].abs() < 1e-3 && (d[1] - 1.0).abs() < 1e-3, "{d:?}");
    }
}
