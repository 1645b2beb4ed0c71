//! The GPU backend's uniform and storage structs (`Params`, `TaskConsts`, `Plant`,
//! `Counters`) have the layout the WGSL declares, member by member: names, offsets and types
//! as naga lays out the assembled shader source, against `offset_of!` of the Rust fields. A
//! size check alone would pass two same-typed fields declared in a different order on the
//! two sides; this one names the field that moved. The shader's copies of Rust constants
//! (sizes, status codes, noise streams) are checked too.

use crate::learner::{Counters, Flag, Params};
use crate::population::gpu::TaskConsts;
use crate::robot::batch::Plant;
use wgpu::naga;

/// A Rust field: name, byte offset, byte size and the scalar its words hold (`f32`, `u32`),
/// or the struct it is.
#[derive(Debug)]
struct Field {
    name: &'static str,
    offset: usize,
    size: usize,
    ty: String,
}

/// The scalar of a Rust field's type name (`[[f32; 4]; 3]` → `f32`), or the struct's own
/// name (`standup::robot::batch::Plant` → `Plant`); a [`Flag`] is its `u32` word.
fn leaf_of(type_name: &str) -> String {
    let t = type_name.trim_start_matches('[');
    let t = t.split(';').next().unwrap_or(t);
    if t == std::any::type_name::<Flag>() {
        return "u32".into();
    }
    t.rsplit("::").next().unwrap_or(t).to_string()
}

/// Size and leaf type of the field that `get` reads.
fn field_of<S, T>(_get: fn(&S) -> &T) -> (usize, String) {
    (
        std::mem::size_of::<T>(),
        leaf_of(std::any::type_name::<T>()),
    )
}

/// The fields of a `#[repr(C)]` struct, listed by name; the list is checked to cover the
/// struct without gaps (a field left out of it is found).
macro_rules! fields {
    ($s:ty { $($f:ident),* $(,)? }) => {{
        let v: Vec<Field> = vec![$({
            let (size, ty) = field_of(|s: &$s| &s.$f);
            Field { name: stringify!($f), offset: std::mem::offset_of!($s, $f), size, ty }
        }),*];
        let mut end = 0;
        let mut sorted: Vec<&Field> = v.iter().collect();
        sorted.sort_by_key(|f| f.offset);
        for f in sorted {
            assert_eq!(f.offset, end, "{}: a field before `{}` is not listed", stringify!($s), f.name);
            end = f.offset + f.size;
        }
        assert_eq!(end, std::mem::size_of::<$s>(), "{}: a field at the end is not listed", stringify!($s));
        v
    }};
}

fn params() -> Vec<Field> {
    fields!(Params {
        dt,
        tau,
        kappa,
        eta_v,
        eta_a,
        sigma0,
        noise_a,
        v0,
        v1,
        v_fail,
        delta_max,
        e_max,
        a_min,
        zero_new_weight,
        k_max_critic,
        k_max_actor,
        trials,
        stop_at_success,
        chunk,
        v_init,
        squash,
        eta_c,
        eta_m,
        actor_delta_max,
        actor_sigma_scaled,
        completion_bootstrap,
        eval_every,
        imitate,
        imitate_epochs,
        mu,
        eval_starts,
        eval_perturb,
        learned_fraction,
        stop_when_learned,
        grid,
        separable,
        grid_n,
        grid_lo,
        grid_hi
    })
}

fn task_consts() -> Vec<Field> {
    fields!(TaskConsts {
        plant,
        start,
        subgoals,
        action_mid,
        action_half,
        set_point_mid,
        set_point_up,
        set_point_down,
        kind,
        n_pairs,
        n_subtasks,
        plant_len,
        substeps,
        periodic,
        steps,
        critic_cap,
        actor_cap,
        critic_len,
        actor_len,
        pair_len,
        nets_len,
        scratch_len,
        state_len,
        mass,
        length,
        gravity,
        friction,
        u_max,
        trial_seconds,
        over_rotation,
        upright,
        hold_seconds,
        theta0,
        stand_height,
        inv_length,
        stand_seconds,
        sigma_s,
        completion_reward,
        n_learners,
        call_steps,
        planned,
        final_sigma_s,
        head_success,
        traj_steps,
        canary_trips,
        zero,
        _pad
    })
}

fn counters() -> Vec<Field> {
    fields!(Counters {
        seed,
        trial,
        step,
        trial_return,
        total_steps,
        subtask,
        status,
        trial_started,
        trial_success,
        first_success,
        first_three,
        consecutive,
        successes,
        diverged_at,
        best_subtask,
        units,
        request,
        merged,
        refused
    })
}

fn plant() -> Vec<Field> {
    fields!(Plant {
        len_s,
        len_h,
        len_t,
        half_width,
        total_mass,
        c_s,
        c_h,
        c_t,
        d_ss,
        d_hh,
        d_tt,
        d_sh,
        d_st,
        d_ht,
        e_ss,
        e_hh,
        e_tt,
        e_sh,
        e_st,
        e_ht,
        gravity,
        dt_sim,
        hip_kp,
        knee_kp,
        hip_kd,
        knee_kd,
        hip_torque_max,
        knee_torque_max,
        hip_min,
        hip_max,
        knee_min,
        knee_max,
        stop_stiffness,
        stop_damping,
        contact_stiffness,
        contact_damping,
        friction_stiffness,
        friction_damping,
        friction,
        hip_lift_height,
        flags,
        _pad
    })
}

/// A WGSL member: name, offset, size and leaf type, as naga computes them.
#[derive(Debug)]
struct Member {
    name: String,
    offset: usize,
    size: usize,
    ty: String,
}

/// The scalar a naga type's words hold, or a struct's name.
fn naga_leaf(module: &naga::Module, ty: naga::Handle<naga::Type>) -> String {
    let t = &module.types[ty];
    match &t.inner {
        naga::TypeInner::Scalar(s) | naga::TypeInner::Vector { scalar: s, .. } => {
            match (s.kind, s.width) {
                (naga::ScalarKind::Float, 4) => "f32".into(),
                (naga::ScalarKind::Uint, 4) => "u32".into(),
                (naga::ScalarKind::Sint, 4) => "i32".into(),
                other => format!("{other:?}"),
            }
        }
        naga::TypeInner::Array { base, .. } => naga_leaf(module, *base),
        naga::TypeInner::Struct { .. } => t.name.clone().unwrap_or_default(),
        other => format!("{other:?}"),
    }
}

/// The members of WGSL struct `name` in `module`, and the struct's size.
fn members(module: &naga::Module, name: &str) -> (Vec<Member>, usize) {
    let (_, t) = module
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("no struct {name} in the shader"));
    let naga::TypeInner::Struct { members, span } = &t.inner else {
        panic!("{name} is not a struct");
    };
    let v = members
        .iter()
        .map(|m| Member {
            name: m.name.clone().unwrap_or_default(),
            offset: m.offset as usize,
            size: module.types[m.ty].inner.size(module.to_ctx()) as usize,
            ty: naga_leaf(module, m.ty),
        })
        .collect();
    (v, *span as usize)
}

/// Every WGSL member has a Rust field of its name at its offset, of its size and scalar
/// (padding, a name starting with `_`, lies within Rust padding); every Rust field but
/// padding is in the WGSL; the Rust struct is at least as large (a
/// buffer of it binds the whole WGSL struct). Returns the mismatches.
fn compare(wgsl: &(Vec<Member>, usize), rust: &[Field], rust_size: usize) -> Vec<String> {
    let mut bad = Vec::new();
    for m in &wgsl.0 {
        if m.name.starts_with('_') {
            // Padding: any Rust padding field may cover it.
            let covered = rust.iter().any(|f| {
                f.name.starts_with('_')
                    && f.offset <= m.offset
                    && m.offset + m.size <= f.offset + f.size
            });
            if !covered {
                bad.push(format!(
                    "WGSL padding `{}` (offset {}) is not Rust padding",
                    m.name, m.offset
                ));
            }
            continue;
        }
        match rust.iter().find(|f| f.name == m.name) {
            None => bad.push(format!(
                "`{}` (WGSL offset {}) has no Rust field",
                m.name, m.offset
            )),
            Some(f) if (f.offset, f.size, &f.ty) != (m.offset, m.size, &m.ty) => bad.push(format!(
                "`{}`: Rust offset {}, {} bytes of {}; WGSL offset {}, {} bytes of {}",
                m.name, f.offset, f.size, f.ty, m.offset, m.size, m.ty
            )),
            Some(_) => {}
        }
    }
    for f in rust {
        if !f.name.starts_with('_') && !wgsl.0.iter().any(|m| m.name == f.name) {
            bad.push(format!("Rust field `{}` is not in the WGSL struct", f.name));
        }
    }
    if rust_size < wgsl.1 {
        bad.push(format!("Rust size {rust_size} < WGSL size {}", wgsl.1));
    }
    bad
}

fn shader() -> naga::Module {
    naga::front::wgsl::parse_str(&crate::gpu::step_source()).expect("the learner shader parses")
}

#[test]
fn params_match_learner_params_member_by_member() {
    let bad = compare(
        &members(&shader(), "LearnerParams"),
        &params(),
        std::mem::size_of::<Params>(),
    );
    assert!(
        bad.is_empty(),
        "Params vs LearnerParams:\n{}",
        bad.join("\n")
    );
}

#[test]
fn task_consts_match_member_by_member() {
    let bad = compare(
        &members(&shader(), "TaskConsts"),
        &task_consts(),
        std::mem::size_of::<TaskConsts>(),
    );
    assert!(bad.is_empty(), "TaskConsts:\n{}", bad.join("\n"));
}

#[test]
fn plant_matches_member_by_member() {
    let bad = compare(
        &members(&shader(), "Plant"),
        &plant(),
        std::mem::size_of::<Plant>(),
    );
    assert!(bad.is_empty(), "Plant:\n{}", bad.join("\n"));
}

/// Two same-typed neighbours declared in the other order are caught, by name: two f32, two
/// flags, a flag and a count.
#[test]
fn a_swap_of_two_same_typed_fields_is_caught() {
    for (x, y, ty) in [
        ("eta_v", "eta_a", "f32"),
        ("actor_sigma_scaled", "completion_bootstrap", "u32"),
        ("zero_new_weight", "k_max_critic", "u32"),
    ] {
        let mut rust = params();
        let i = rust.iter().position(|f| f.name == x).unwrap();
        let j = rust.iter().position(|f| f.name == y).unwrap();
        let (a, b) = (rust[i].offset, rust[j].offset);
        rust[i].offset = b;
        rust[j].offset = a;
        let bad = compare(
            &members(&shader(), "LearnerParams"),
            &rust,
            std::mem::size_of::<Params>(),
        );
        assert_eq!(bad.len(), 2, "{bad:?}");
        assert!(
            bad[0].starts_with(&format!("`{x}`")) && bad[1].starts_with(&format!("`{y}`")),
            "{bad:?}"
        );
        // And in the WGSL: the same struct source with the two members exchanged.
        let src = crate::gpu::step_source().replacen(
            &format!("    {x}: {ty},\n    {y}: {ty},"),
            &format!("    {y}: {ty},\n    {x}: {ty},"),
            1,
        );
        assert_ne!(
            src,
            crate::gpu::step_source(),
            "`{x}` and `{y}` are declared in this order"
        );
        let module = naga::front::wgsl::parse_str(&src).unwrap();
        let bad = compare(
            &members(&module, "LearnerParams"),
            &params(),
            std::mem::size_of::<Params>(),
        );
        assert_eq!(bad.len(), 2, "{bad:?}");
    }
}

#[test]
fn the_field_list_is_read_from_the_struct() {
    assert_eq!(leaf_of("[[f32; 4]; 3]"), "f32");
    assert_eq!(leaf_of("u32"), "u32");
    assert_eq!(leaf_of("standup::robot::batch::Plant"), "Plant");
    assert_eq!(leaf_of(std::any::type_name::<[Flag; 2]>()), "u32");
    let f = task_consts();
    let start = f.iter().find(|f| f.name == "start").unwrap();
    assert_eq!((start.size, start.ty.as_str()), (96, "u32"));
}

#[test]
fn counters_match_member_by_member() {
    let bad = compare(
        &members(&shader(), "Counters"),
        &counters(),
        std::mem::size_of::<Counters>(),
    );
    assert!(bad.is_empty(), "Counters:\n{}", bad.join("\n"));
}

/// The value of the shader's `const name: u32`.
fn constant(module: &naga::Module, name: &str) -> u32 {
    let (_, c) = module
        .constants
        .iter()
        .find(|(_, c)| c.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("no const {name} in the shader"));
    match module.global_expressions[c.init] {
        naga::Expression::Literal(naga::Literal::U32(v)) => v,
        ref e => panic!("const {name} = {e:?}: not a u32"),
    }
}

/// The shader's copies of the Rust constants that size its structs, buffers and loops, and
/// of the codes both sides write.
#[test]
fn wgsl_constants_match_the_rust_ones() {
    use crate::learner::status;
    let m = shader();
    for (name, rust) in [
        ("MAX_DIM", crate::learner::MAX_DIM as u32),
        ("MAX_ACT", crate::learner::MAX_ACT as u32),
        ("MAX_NETS", crate::learner::MAX_NETS as u32),
        (
            "EVENT_CAPACITY",
            crate::population::gpu::EVENT_CAPACITY as u32,
        ),
        ("EVENT_STRIDE", crate::population::gpu::EVENT_STRIDE as u32),
        ("SUM_LANES", crate::gsbf::SUM_LANES as u32),
        ("GRID_MAX_DIM", crate::gsbf::GRID_MAX_DIM as u32),
        ("GRID_MAX_AXIS", crate::gsbf::GRID_MAX_AXIS as u32),
        (
            "GRID_SLOT",
            (crate::gsbf::GRID_MAX_DIM * crate::gsbf::GRID_MAX_AXIS) as u32,
        ),
        ("N_SUBTASKS", crate::task::hierarchical::N_SUBTASKS as u32),
        ("STATUS_RUNNING", status::RUNNING),
        ("STATUS_SUCCEEDED", status::SUCCEEDED),
        ("STATUS_BUDGET", status::BUDGET),
        ("STATUS_DIVERGED", status::DIVERGED),
        ("STREAM_ACTOR_NOISE", crate::rng::stream::ACTOR_NOISE),
        ("STREAM_INITIAL_STATE", crate::rng::stream::INITIAL_STATE),
    ] {
        assert_eq!(constant(&m, name), rust, "const {name} in the shader");
    }
}

/// The shader's copies of the f32 constants of the plant's sines and cosines
/// (`batch::sincos_fast`) and of the softmax's exp (`gsbf::exp_fast`), bit for bit.
#[test]
fn wgsl_sincos_and_exp_constants_match_the_rust_ones() {
    let m = shader();
    let consts = crate::robot::batch::sincos_constants()
        .into_iter()
        .chain(crate::gsbf::exp_constants());
    for (name, rust) in consts {
        let (_, c) = m
            .constants
            .iter()
            .find(|(_, c)| c.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("no const {name} in the shader"));
        match m.global_expressions[c.init] {
            naga::Expression::Literal(naga::Literal::F32(v)) => {
                assert_eq!(v.to_bits(), rust.to_bits(), "const {name} in the shader")
            }
            ref e => panic!("const {name} = {e:?}: not an f32"),
        }
    }
}
