//! The robot: a swerve-drive platform with mass, its modules' drive and steer motors, tyres,
//! casters, pushes from any direction and a velocity command.
//!
//! # Model
//! * **Platform**: a rigid body in the plane (mass, yaw inertia `m·k²`, centre of mass),
//!   integrated in the world frame at the control rate (100 µs) with symplectic Euler, so
//!   momentum changes by exactly the applied impulse. Normal loads are the static,
//!   minimum-norm share of the weight over the module and caster contacts (no load transfer).
//! * **Swerve module**: a drive motor turning the wheel (radius, gear) and a steer motor
//!   turning the module about its vertical axis, each the validated BLDC drive of
//!   [`crate::plant`] with its cascade PI (the crate's `drive` module, reversible); the wheel's and
//!   the module's inertia are folded into the rotors'. The steer loop is angle → module rate
//!   reference (`gain · error`, limited) → the steer motor's speed PI.
//! * **Tyre**: a bristle (elasto-plastic) model: the slip displacement `z` integrates the
//!   contact's slip velocity (longitudinal: contact speed − ω·r; lateral: contact speed
//!   across the wheel); the force is `−(k·z + c·ż)`, and `|k·z|` and the force are limited to
//!   μ·N (sliding). The contact is `trail` behind the steer axis, so the lateral force loads
//!   the steer motor with `F_lat · trail / gear` (and a steering module scrubs). Steer-bearing
//!   friction is Coulomb plus Stribeck stiction, smoothed through zero.
//! * **Casters**: support points with rolling resistance `c_rr · N` against their velocity,
//!   free to swivel (no lateral force).
//! * **Pushes**: trapezoids of a force at a fixed angle in the robot frame, applied at a
//!   point (a handle), with an optional yaw torque.
//! * **People** ([`person`]): a hand that walks a speed profile and pulls or pushes the
//!   handle through a spring-damper arm, saturating at the person's maximum force — the
//!   push that yields when the robot moves, for closed-loop runs.
//! * **Command**: a platform velocity (vx, vy, ωz) of the robot origin, from the scenario's
//!   timeline or live; inverse kinematics gives each module's angle and wheel speed, turning
//!   the module by the shortest way (never more than 90°: it reverses the wheel instead of
//!   flipping the module), keeping its angle when its speed is below 1 mm/s, and scaling the
//!   wheel speed by the cosine of the steering error.
//!
//! # Coupling and time base
//! Each control period the tyre forces are evaluated from the platform's velocity and the
//! motors' speeds, and held as the motors' load torques over the period's plant steps (the
//! stiffest coupled mode, the wheel's inertia on the tyre spring, has ω·100 µs ≈ 0.02); the
//! platform then advances with those forces, and the slip displacements with the period's
//! mean wheel and steer speeds.

pub mod command;
pub mod params;
pub mod person;
pub mod plot;
pub mod scenario;
pub mod sim;

pub use params::RobotParams;
pub use scenario::{AnyScenario, RobotScenario};
pub use sim::{RobotRunConfig, RobotSample, RobotSimulation};

/// Most swerve modules a robot may have: the [`pushsense_shared::MAX_MOTOR_CHANNELS`]
/// capacity of a sample, two motors each.
pub const MAX_MODULES: usize = pushsense_shared::MAX_MOTOR_CHANNELS / 2;
