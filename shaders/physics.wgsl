// Entry point of the physics-only pipeline (learning off): every learner's robot advances
// `substeps` physics sub-steps holding its own set-points. One invocation per learner.
// Prepended at load time: robot.wgsl.

struct PhysicsParams {
    n_learners: u32,
    substeps: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: PhysicsParams;
@group(0) @binding(1) var<storage, read> plants: array<Plant>;
@group(0) @binding(2) var<storage, read_write> states: array<RobotState>;
@group(0) @binding(3) var<storage, read> set_points: array<vec2<f32>>;

@compute @workgroup_size(64)
fn physics_main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.n_learners {
        return;
    }
    var st = states[i];
    advance(plants[i], &st, set_points[i], params.substeps);
    states[i] = st;
}
