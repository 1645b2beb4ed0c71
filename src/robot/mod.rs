//! The plant only: Table 1 parameters, kinematics, equations of motion, ground contact, PD
//! servo, integrator (docs/model.md §2–3). No learning here.
//!
//! Two forms of the same equations:
//! - [`reference`](mod@reference): scalar f64, readable against docs/model.md, for tests;
//! - [`batch`]: f32 over `Pod` structs, what the population backends run and the shaders mirror.

pub mod batch;
pub mod lane;
pub(crate) mod params;
pub mod reference;

pub use batch::{Observation, Plant, RobotState};
pub use params::{Integrator, RobotParams};

/// The contact points, in the bit order of the contact masks.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Point {
    Heel,
    Toe,
    Knee,
    Hip,
    Head,
}

/// All contact points in mask order.
pub(crate) const POINTS: [Point; 5] = [
    Point::Heel,
    Point::Toe,
    Point::Knee,
    Point::Hip,
    Point::Head,
];

impl Point {
    /// One-letter name used in CSV logs: h heel, t toe, k knee, p hip, d head.
    pub(crate) fn letter(self) -> char {
        match self {
            Point::Heel => 'h',
            Point::Toe => 't',
            Point::Knee => 'k',
            Point::Hip => 'p',
            Point::Head => 'd',
        }
    }
}

/// The columns of `standup simulate`'s CSV (docs/cli.md), after `t`.
pub const CSV_COLUMNS: &str = "x,y,pitch,theta1,theta2,dx,dy,dpitch,dtheta1,dtheta2,head_height,\
                               com_x,com_y,com_offset,energy,tau1,tau2,contacts";

/// One CSV row of a robot state in [`CSV_COLUMNS`] order, after `t` (no newline).
pub fn csv_row(plant: &Plant, st: &RobotState, t: f64) -> String {
    let o = batch::observe(plant, st);
    format!(
        "{t:.4},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.4},{:.3},{:.3},{}",
        st.q[0],
        st.q[1],
        o.pitch,
        o.theta1,
        o.theta2,
        st.qd[0],
        st.qd[1],
        o.dpitch,
        o.dtheta1,
        o.dtheta2,
        o.head_height,
        o.com_x,
        o.com_y,
        o.com_offset,
        batch::energy(plant, st),
        st.tau[0],
        st.tau[1],
        contact_letters(st.touching)
    )
}

/// The letters of the points set in a contact mask, in mask order.
pub fn contact_letters(mask: u32) -> String {
    POINTS
        .iter()
        .enumerate()
        .filter(|(i, _)| mask & (1 << i) != 0)
        .map(|(_, p)| p.letter())
        .collect()
}

/// Which parts of the physics are on (all on by default).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Switches {
    pub gravity: bool,
    pub contact: bool,
    pub servo: bool,
}

impl Default for Switches {
    fn default() -> Self {
        Switches {
            gravity: true,
            contact: true,
            servo: true,
        }
    }
}

/// Number of physics sub-steps in a control step of `dt` seconds.
pub(crate) fn substeps_per_control(dt: f64, dt_sim: f64) -> u32 {
    ((dt / dt_sim).round() as u32).max(1)
}

/// A robot at rest at the pose (θ1, θ2, θp), lifted so its lowest contact point is `height`
/// above the ground (f32 form). The foot centre starts at x = 0.
pub fn place(pl: &Plant, hip: f32, knee: f32, pitch: f32, height: f32) -> RobotState {
    let mut st = RobotState::at_pose(hip, knee, pitch, 0.0, 0.0);
    st.q[1] = height - batch::lowest_point(pl, &st);
    st
}

/// The initial state x(0) of every trial (docs/model.md §3.5): the seated pose of Table 2
/// placed with its lowest point on the floor, then `settle_time` seconds with the servo
/// holding the initial joint angles, no learning and no failure checks. Deterministic.
pub fn initial_state(p: &RobotParams, pl: &Plant) -> RobotState {
    let (hip, knee, pitch) = (
        p.initial_hip as f32,
        p.initial_knee as f32,
        p.initial_pitch as f32,
    );
    let mut st = place(pl, hip, knee, pitch, 0.0);
    settle(pl, &mut st, p.settle_time);
    st
}

/// Run the settle phase in place: the servo's set-points are the joint angles the state starts
/// with, held for `seconds`; then the trial bookkeeping is cleared. Returns the failure mask
/// the settle raised (docs/model.md §3.6; 0 when the robot did not fall).
pub fn settle(pl: &Plant, st: &mut RobotState, seconds: f64) -> u32 {
    let o = batch::observe(pl, st);
    let n = (seconds / pl.dt_sim as f64).round() as u32;
    batch::advance(pl, st, [o.theta1, o.theta2], n);
    let failure = st.failure;
    st.clear_trial_flags();
    failure
}

/// Servo set-points that hold the initial state x(0): the Table 2 joint angles (θ1, θ2).
pub fn initial_target(p: &RobotParams) -> [f32; 2] {
    [p.initial_hip as f32, p.initial_knee as f32]
}

/// Head height at which an Exp. 1 trial counts as standing: 0.9 l (docs/model.md §3.6).
pub fn standing_height(p: &RobotParams) -> f64 {
    0.9 * p.total_length()
}
