use super::*;

const DT: f64 = 0.033;
/// Tolerance on constraint rows recomputed from the returned u (clarabel feasibility 1e-8,
/// relaxed for equilibration and AlmostSolved).
const ROW_TOLERANCE: f64 = 1e-6;

/// Heading-0 pose whose projection point is `point`.
fn pose_at(point: [f64; 2], d: f64) -> [f64; 3] {
    [point[0] - d, point[1], 0.0]
}

fn params_with_delta(delta: f64) -> FcbfParams {
    FcbfParams {
        delta,
        ..FcbfParams::default()
    }
}

fn neighbours_of(edges: &[(usize, usize)], i: usize) -> Vec<usize> {
    edges
        .iter()
        .filter_map(|&(a, b)| {
            if a == i {
                Some(b)
            } else if b == i {
                Some(a)
            } else {
                None
            }
        })
        .collect()
}

fn squared_distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

/// Independent check of one outcome against the constraint definitions (no row dropping).
fn assert_outcome_valid(
    params: &FcbfParams,
    me: usize,
    poses: &[[f64; 3]],
    nbrs: &[usize],
    out: &ControlOutcome,
) {
    let u = out.u;
    assert!(u[0].is_finite() && u[1].is_finite(), "non-finite u {u:?}");
    assert!(
        u[0].hypot(u[1]) <= params.v_max * (1.0 + 1e-9),
        "speed {u:?}"
    );
    if out.mode == ControlMode::Stopped {
        assert_eq!(u, [0.0, 0.0]);
        return;
    }
    let d = params.projection_distance;
    let x = projection_point(poses[me], d);
    let dot = |a: [f64; 2]| a[0] * u[0] + a[1] * u[1];
    for (j, &pose) in poses.iter().enumerate() {
        if j == me {
            continue;
        }
        let xj = projection_point(pose, d);
        let diff = [x[0] - xj[0], x[1] - xj[1]];
        let h_s = squared_distance(x, xj) - params.safety_radius.powi(2);
        let safety = 2.0 * dot(diff) + params.barrier_gain / 2.0 * h_s.powi(3);
        assert!(
            safety >= -ROW_TOLERANCE,
            "collision row with robot {j} violated: {safety}"
        );
        if out.mode == ControlMode::Nominal && nbrs.contains(&j) {
            let h = params.delta.powi(2) - squared_distance(x, xj);
            let fcbf = -2.0 * dot(diff) + alpha_bar(h, params.gamma, params.rho) / 2.0;
            assert!(
                fcbf >= -ROW_TOLERANCE,
                "FCBF row with robot {j} violated: {fcbf}"
            );
        }
    }
    let margin = params.safety_radius / 2.0;
    let gain = 0.4 * params.barrier_gain;
    let a = params.arena;
    assert!(u[0] <= gain * (a.x_max - margin - x[0]).powi(3) + ROW_TOLERANCE);
    assert!(-u[0] <= gain * (x[0] - a.x_min - margin).powi(3) + ROW_TOLERANCE);
    assert!(u[1] <= gain * (a.y_max - margin - x[1]).powi(3) + ROW_TOLERANCE);
    assert!(-u[1] <= gain * (x[1] - a.y_min - margin).powi(3) + ROW_TOLERANCE);
    if out.mode == ControlMode::Nominal {
        assert_eq!(out.max_slack, 0.0);
    }
}

/// Single-integrator team: every robot in `controlled` runs its own controller on the same
/// snapshot of poses, then all move by Euler steps (heading fixed, so the projection point
/// moves exactly by u dt).
struct Team {
    params: FcbfParams,
    poses: Vec<[f64; 3]>,
    controllers: Vec<FcbfController>,
    controlled: Vec<bool>,
    edges: Vec<(usize, usize)>,
}

impl Team {
    fn new(params: FcbfParams, points: &[[f64; 2]], edges: &[(usize, usize)]) -> Self {
        let poses = points
            .iter()
            .map(|&p| pose_at(p, params.projection_distance))
            .collect();
        Self {
            params,
            poses,
            controllers: points
                .iter()
                .map(|_| FcbfController::new(params).unwrap())
                .collect(),
            controlled: vec![true; points.len()],
            edges: edges.to_vec(),
        }
    }

    fn step(&mut self) -> Vec<ControlOutcome> {
        let snapshot = self.poses.clone();
        let mut outcomes = Vec::new();
        for i in 0..snapshot.len() {
            if !self.controlled[i] {
                continue;
            }
            let nbrs = neighbours_of(&self.edges, i);
            let out = self.controllers[i].compute(i, &snapshot, &nbrs).unwrap();
            assert_outcome_valid(&self.params, i, &snapshot, &nbrs, &out);
            self.poses[i][0] += out.u[0] * DT;
            self.poses[i][1] += out.u[1] * DT;
            outcomes.push(out);
        }
        outcomes
    }

    fn point(&self, i: usize) -> [f64; 2] {
        projection_point(self.poses[i], self.params.projection_distance)
    }

    fn edge_h(&self, (i, j): (usize, usize)) -> f64 {
        self.params.delta.powi(2) - squared_distance(self.point(i), self.point(j))
    }

    fn min_pair_distance(&self) -> f64 {
        let n = self.poses.len();
        let mut min = f64::INFINITY;
        for i in 0..n {
            for j in i + 1..n {
                min = min.min(squared_distance(self.point(i), self.point(j)).sqrt());
            }
        }
        min
    }
}

/// How far below zero an Euler step can push h = Δ² − ‖x_i − x_j‖² when both robots follow
/// ḣ ≥ −γ√h (ρ = 0.5): min over h of h − dt γ √h is −(dt γ)²/4, plus the second-order term
/// ‖Δ(x_i − x_j)‖² ≤ (2 v_max dt)².
fn edge_discretisation_tolerance(params: &FcbfParams) -> f64 {
    (DT * params.gamma).powi(2) / 4.0 + (2.0 * params.v_max * DT).powi(2)
}

#[test]
fn nominal_solution_is_the_analytic_minimum_norm_input() {
    let params = params_with_delta(0.8);
    let d = params.projection_distance;
    let xi = [0.1, 0.2];
    let xj = [0.1 + 0.85 * 0.6, 0.2 + 0.85 * 0.8];
    let poses = [pose_at(xi, d), pose_at(xj, d)];
    let mut controller = FcbfController::new(params).unwrap();
    let out = controller.compute(0, &poses, &[1]).unwrap();
    assert_eq!(out.mode, ControlMode::Nominal);
    // Single active half-space aᵀu ≤ b with b < 0: minimum-norm point is a b / ‖a‖².
    let a = [2.0 * (xi[0] - xj[0]), 2.0 * (xi[1] - xj[1])];
    let h = 0.8f64.powi(2) - 0.85f64.powi(2);
    let b = -params.gamma * (-h).sqrt() / 2.0;
    let norm2 = a[0] * a[0] + a[1] * a[1];
    let expected = [a[0] * b / norm2, a[1] * b / norm2];
    assert!(
        expected[0].hypot(expected[1]) < params.v_max * (PI / 8.0).cos(),
        "speed must not bind"
    );
    assert!(
        (out.u[0] - expected[0]).abs() < 1e-6 && (out.u[1] - expected[1]).abs() < 1e-6,
        "{:?} vs {expected:?}",
        out.u
    );

    // With the edge already formed the least-effort input is zero.
    let near = [pose_at(xi, d), pose_at([xi[0] + 0.5, xi[1]], d)];
    let out = controller.compute(0, &near, &[1]).unwrap();
    assert_eq!(out.mode, ControlMode::Nominal);
    assert!(out.u[0].hypot(out.u[1]) < 1e-7, "{:?}", out.u);
}

#[test]
fn saturated_solution_uses_the_octagon_and_the_least_slack() {
    let params = params_with_delta(0.8);
    let d = params.projection_distance;
    let poses = [pose_at([-0.6, 0.0], d), pose_at([0.6, 0.0], d)];
    let out = FcbfController::new(params)
        .unwrap()
        .compute(0, &poses, &[1])
        .unwrap();
    assert_eq!(out.mode, ControlMode::FcbfSlack);
    // Row: a = 2(x_i − x_j) = (−2.4, 0), b = ᾱ(h)/2 with h = 0.64 − 1.44. Minimising
    // t² + w(|b| − 2.4 t)² over the speed t along +x gives t* = 2.4 w |b| / (1 + 2.4² w),
    // which exceeds the octagon's facet distance v_max cos(π/8), so u sits on that facet.
    let b = alpha_bar(0.64 - 1.44, params.gamma, params.rho) / 2.0;
    let w = params.slack_weight;
    let t_free = 2.4 * w * b.abs() / (1.0 + 2.4 * 2.4 * w);
    let v_facet = params.v_max * (PI / 8.0).cos();
    assert!(t_free > v_facet);
    assert!(
        (out.u[0] - v_facet).abs() < 1e-6 && out.u[1].abs() < 1e-6,
        "{out:?}"
    );
    assert!(
        (out.max_slack - (b.abs() - 2.4 * v_facet)).abs() < 1e-6,
        "{out:?}"
    );
}

#[test]
fn two_robots_assemble_their_edge_within_the_fcbf_bound() {
    let params = params_with_delta(0.8);
    let d0: f64 = 1.2;
    let mut team = Team::new(params, &[[-0.6, 0.05], [0.6, -0.05]], &[(0, 1)]);
    let d0_actual = squared_distance(team.point(0), team.point(1)).sqrt();
    assert!((d0_actual - (d0 * d0 + 0.01).sqrt()).abs() < 1e-12);

    // Continuous-time bound: |h| shrinks at least at min(γ|h|^ρ, 4 Δ v_min) (FCBF rate, or
    // both robots saturated at the octagon's inner radius v_min while ‖x_i − x_j‖ ≥ Δ),
    // and 1/min(a, b) ≤ 1/a + 1/b.
    let h0 = (params.delta.powi(2) - d0_actual.powi(2)).abs();
    let v_min = params.v_max * (PI / 8.0).cos();
    let time_bound = h0.powf(1.0 - params.rho) / (params.gamma * (1.0 - params.rho))
        + h0 / (4.0 * params.delta * v_min);
    let tick_bound = (time_bound / DT).ceil() as usize + 2;
    // Nobody can close the gap faster than both robots at v_max.
    let tick_floor = ((d0_actual - params.delta) / (2.0 * params.v_max * DT)).floor() as usize;

    let mut ticks = None;
    let mut used_slack = false;
    for tick in 1..=10 * tick_bound {
        let outcomes = team.step();
        used_slack |= outcomes.iter().any(|o| o.mode == ControlMode::FcbfSlack);
        assert!(outcomes.iter().all(|o| o.mode != ControlMode::Stopped));
        if team.edge_h((0, 1)) >= 0.0 {
            ticks = Some(tick);
            break;
        }
    }
    let ticks = ticks.expect("edge never assembled");
    assert!(ticks <= tick_bound, "{ticks} ticks > bound {tick_bound}");
    assert!(
        ticks >= tick_floor,
        "{ticks} ticks < physical floor {tick_floor}"
    );
    assert!(
        used_slack,
        "the speed limit binds at 1.2 m, so the FCBF rows must need slack"
    );

    // Once assembled the robots stop and the edge stays.
    for _ in 0..100 {
        team.step();
        assert!(team.edge_h((0, 1)) >= -edge_discretisation_tolerance(&params));
    }
    let last = team.step();
    assert!(
        last.iter()
            .all(|o| o.mode == ControlMode::Nominal && o.u[0].hypot(o.u[1]) < 1e-6),
        "{last:?}"
    );
}

#[test]
fn formed_edges_are_kept_while_new_edges_form() {
    let params = params_with_delta(0.8);
    let points = [[-0.9, 0.0], [-0.3, 0.1], [0.3, -0.1], [0.9, 0.05]];
    let old_edges = [(0, 1), (1, 2), (2, 3)];
    let new_edges = [(0, 2), (1, 3)];
    let all: Vec<_> = old_edges.iter().chain(new_edges.iter()).copied().collect();
    let mut team = Team::new(params, &points, &all);
    for &e in &old_edges {
        assert!(team.edge_h(e) > 0.0);
    }
    for &e in &new_edges {
        assert!(team.edge_h(e) < 0.0);
    }
    let tolerance = edge_discretisation_tolerance(&params);
    let mut formed: Vec<bool> = all.iter().map(|&e| team.edge_h(e) >= 0.0).collect();
    let mut all_formed_at = None;
    for tick in 1..=600 {
        team.step();
        for (k, &e) in all.iter().enumerate() {
            let h = team.edge_h(e);
            if formed[k] {
                assert!(h >= -tolerance, "edge {e:?} broken at tick {tick}: h = {h}");
            }
            formed[k] |= h >= 0.0;
        }
        assert!(team.min_pair_distance() >= params.safety_radius - 1e-9);
        if all_formed_at.is_none() && all.iter().all(|&e| team.edge_h(e) >= 0.0) {
            all_formed_at = Some(tick);
        }
    }
    assert!(
        all_formed_at.is_some(),
        "new edges never assembled: {:?}",
        all.iter().map(|&e| team.edge_h(e)).collect::<Vec<_>>()
    );
}

fn assert_stays_safe(mut team: Team, ticks: usize) {
    let params = team.params;
    let margin = params.safety_radius / 2.0;
    let initial_gap: f64 = team
        .edges
        .iter()
        .map(|&e| team.edge_h(e))
        .fold(f64::INFINITY, f64::min);
    for tick in 0..ticks {
        team.step();
        let min = team.min_pair_distance();
        assert!(
            min >= params.safety_radius - 1e-9,
            "pair at {min} m at tick {tick}"
        );
        for i in 0..team.poses.len() {
            let [x, y] = team.point(i);
            let a = params.arena;
            assert!(
                x <= a.x_max - margin + 1e-9 && x >= a.x_min + margin - 1e-9,
                "robot {i} x = {x}"
            );
            assert!(
                y <= a.y_max - margin + 1e-9 && y >= a.y_min + margin - 1e-9,
                "robot {i} y = {y}"
            );
        }
    }
    // The robots did move towards their partners.
    let final_gap: f64 = team
        .edges
        .iter()
        .map(|&e| team.edge_h(e))
        .fold(f64::INFINITY, f64::min);
    assert!(final_gap > initial_gap);
}

#[test]
fn robots_driven_through_each_other_keep_the_safety_distance() {
    let params = params_with_delta(0.25);
    // Diagonal partners across a square: all four converge on the centre.
    let square = [[-0.5, -0.5], [0.5, -0.49], [0.5, 0.5], [-0.49, 0.5]];
    assert_stays_safe(Team::new(params, &square, &[(0, 2), (1, 3)]), 400);
    // Partners on a line with an idle robot between them.
    let line = [[-0.8, 0.0], [0.0, 0.005], [0.8, 0.0]];
    assert_stays_safe(Team::new(params, &line, &[(0, 2)]), 400);
    // Head-on swap-like approach along a wall.
    let wall = [[-1.0, -0.9], [1.0, -0.9], [0.0, -0.88]];
    assert_stays_safe(Team::new(params, &wall, &[(0, 1)]), 400);
}

#[test]
fn edge_across_the_wall_needs_slack_and_the_wall_holds() {
    let params = params_with_delta(0.3);
    // Robot 1 sits outside the arena and does not move; robot 0 is pulled into the wall.
    let mut team = Team::new(params, &[[1.2, 0.0], [2.5, 0.0]], &[(0, 1)]);
    team.controlled[1] = false;
    let wall_limit = params.arena.x_max - params.safety_radius / 2.0;
    let mut modes = Vec::new();
    for _ in 0..300 {
        let out = team.step();
        modes.push(out[0].mode);
        assert!(team.point(0)[0] <= wall_limit + 1e-9);
    }
    assert!(
        modes.iter().all(|&m| m != ControlMode::Nominal),
        "{modes:?}"
    );
    assert!(modes.contains(&ControlMode::FcbfSlack));
    // It ends up pressed against the wall.
    assert!(
        wall_limit - team.point(0)[0] < 0.1,
        "x = {}",
        team.point(0)[0]
    );
}

#[test]
fn overlapping_robots_stop() {
    let params = FcbfParams::default();
    let mut controller = FcbfController::new(params).unwrap();
    let poses = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]];
    let out = controller.compute(0, &poses, &[1]).unwrap();
    assert_eq!(
        out,
        ControlOutcome {
            u: [0.0, 0.0],
            mode: ControlMode::Stopped,
            max_slack: 0.0
        }
    );
}

#[test]
fn bad_inputs_give_errors_and_never_nan() {
    let mut controller = FcbfController::new(FcbfParams::default()).unwrap();
    let good = [[0.0, 0.0, 0.0], [0.5, 0.0, 1.0], [-0.5, 0.3, 2.0]];
    let mut nan = good;
    nan[2][2] = f64::NAN;
    let err = controller.compute(0, &nan, &[1]).unwrap_err();
    assert!(
        matches!(err, ControllerError::NonFinitePose { robot: 2, .. }),
        "{err}"
    );
    assert!(err.to_string().starts_with("pose of robot 2 is not finite"));
    assert_eq!(
        controller.compute(3, &good, &[]).unwrap_err(),
        ControllerError::RobotOutOfRange {
            index: 3,
            robots: 3
        }
    );
    assert_eq!(
        controller.compute(0, &good, &[5]).unwrap_err(),
        ControllerError::RobotOutOfRange {
            index: 5,
            robots: 3
        }
    );
    assert_eq!(
        controller.compute(1, &good, &[1]).unwrap_err(),
        ControllerError::SelfNeighbour { robot: 1 }
    );
    assert!(controller.compute(0, &[], &[]).is_err());

    // Finite but absurd poses overflow the barriers: still a finite command.
    let far = [[0.0, 0.0, 0.0], [1e200, -1e200, 0.0]];
    let out = controller.compute(0, &far, &[1]).unwrap();
    assert!(out.u[0].is_finite() && out.u[1].is_finite());
    assert!(out.u[0].hypot(out.u[1]) <= 0.2 * (1.0 + 1e-9));
    // A lone robot has nothing to do.
    let out = controller.compute(0, &good[..1], &[]).unwrap();
    assert_eq!(out.mode, ControlMode::Nominal);
    assert!(out.u[0].hypot(out.u[1]) < 1e-7);
}

#[test]
fn rejects_bad_parameters() {
    let base = FcbfParams::default();
    let cases = [
        (
            "delta",
            FcbfParams {
                delta: -1.0,
                ..base
            },
        ),
        ("delta", FcbfParams { delta: 0.1, ..base }), // not above the safety radius
        ("gamma", FcbfParams { gamma: 0.0, ..base }),
        ("rho", FcbfParams { rho: 1.0, ..base }),
        (
            "rho",
            FcbfParams {
                rho: f64::NAN,
                ..base
            },
        ),
        (
            "safety_radius",
            FcbfParams {
                safety_radius: f64::INFINITY,
                ..base
            },
        ),
        (
            "barrier_gain",
            FcbfParams {
                barrier_gain: -3.0,
                ..base
            },
        ),
        ("v_max", FcbfParams { v_max: 0.0, ..base }),
        (
            "projection_distance",
            FcbfParams {
                projection_distance: 0.0,
                ..base
            },
        ),
        (
            "sensing_radius",
            FcbfParams {
                sensing_radius: 0.0,
                ..base
            },
        ),
        (
            "slack_weight",
            FcbfParams {
                slack_weight: f64::NAN,
                ..base
            },
        ),
        (
            "arena.x_max",
            FcbfParams {
                arena: Arena {
                    x_max: -1.5,
                    ..Arena::ROBOTARIUM
                },
                ..base
            },
        ),
        (
            "arena.y_min",
            FcbfParams {
                arena: Arena {
                    y_min: f64::NEG_INFINITY,
                    ..Arena::ROBOTARIUM
                },
                ..base
            },
        ),
    ];
    for (expected, params) in cases {
        match FcbfController::new(params) {
            Err(ControllerError::BadParameter { name, .. }) => assert_eq!(name, expected),
            other => panic!("{expected}: got {other:?}"),
        }
    }
    assert!(
        FcbfController::new(FcbfParams {
            sensing_radius: 0.5,
            ..base
        })
        .is_ok()
    );
}

#[test]
fn sensing_radius_limits_collision_rows() {
    // Robot 0 is pulled towards robot 2 (edge, h < 0) straight through robot 1, 0.2 m away.
    let points = [[0.0, 0.0], [0.2, 0.0], [1.0, 0.0]];
    let run = |sensing_radius: f64| {
        let params = FcbfParams {
            sensing_radius,
            ..FcbfParams::default()
        };
        let poses: Vec<_> = points
            .iter()
            .map(|&p| pose_at(p, params.projection_distance))
            .collect();
        FcbfController::new(params)
            .unwrap()
            .compute(0, &poses, &[2])
            .unwrap()
    };
    // Robot 1 sensed: the collision row caps u_x at b/|a| = (κ/2) h_s³ / (2 · 0.2).
    let h_s: f64 = 0.2 * 0.2 - 0.17 * 0.17;
    let cap = 50.0 * h_s.powi(3) / 0.4;
    let sensed = run(f64::INFINITY);
    assert!(sensed.u[0] <= cap + 1e-7, "{sensed:?}");
    // Robot 1 outside the sensing radius: full speed towards robot 2.
    let unsensed = run(0.1);
    assert!(unsensed.u[0] > 0.18, "{unsensed:?}");
}

#[test]
fn alpha_bar_matches_its_definition() {
    assert_eq!(alpha_bar(0.0, 2.0, 0.5), 0.0);
    assert!((alpha_bar(0.25, 2.0, 0.5) - 1.0).abs() < 1e-15);
    assert!((alpha_bar(-0.25, 2.0, 0.5) + 1.0).abs() < 1e-15);
    assert_eq!(alpha_bar(-3.0, 10.0, 0.0), -10.0);
}

#[test]
fn projection_point_is_ahead_along_the_heading() {
    let p = projection_point([1.0, -2.0, PI / 2.0], 0.05);
    assert!((p[0] - 1.0).abs() < 1e-15 && (p[1] + 1.95).abs() < 1e-15);
    let p = projection_point([0.0, 0.0, PI], 0.1);
    assert!((p[0] + 0.1).abs() < 1e-15 && p[1].abs() < 1e-15);
}

#[test]
fn si_to_unicycle_matches_the_formulas_and_limits() {
    let limits = UnicycleLimits::default();
    assert!((limits.max_angular_velocity - 3.636).abs() < 1e-3);
    let (heading, d) = (0.7_f64, 0.05);
    let u = [0.03, -0.02];
    let (v, w) = si_to_unicycle(u, heading, d, limits).unwrap();
    assert!((v - (heading.cos() * u[0] + heading.sin() * u[1])).abs() < 1e-15);
    assert!((w - (-heading.sin() * u[0] + heading.cos() * u[1]) / d).abs() < 1e-12);
    // The mapping inverts the projection-point kinematics ẋ = v h + d ω h⊥.
    let h = [heading.cos(), heading.sin()];
    let back = [v * h[0] - d * w * h[1], v * h[1] + d * w * h[0]];
    assert!((back[0] - u[0]).abs() < 1e-15 && (back[1] - u[1]).abs() < 1e-15);

    // Limits: forward 0.5 m/s, sideways 0.5 m/s → ω = 10 rad/s.
    let (v, w) = si_to_unicycle([0.5, 0.0], 0.0, d, limits).unwrap();
    assert_eq!((v, w), (0.2, 0.0));
    let (v, w) = si_to_unicycle([0.0, -0.5], 0.0, d, limits).unwrap();
    assert_eq!((v, w), (0.0, -limits.max_angular_velocity));
}

/// The projection-point velocity a unicycle command (v, ω) produces at `heading`.
fn projection_velocity(v: f64, w: f64, heading: f64, d: f64) -> [f64; 2] {
    let h = [heading.cos(), heading.sin()];
    [v * h[0] - d * w * h[1], v * h[1] + d * w * h[0]]
}

#[test]
fn si_to_unicycle_keeps_the_direction_of_u_when_a_limit_binds() {
    let limits = UnicycleLimits::default();
    let d = 0.05;
    // |u| = 0.2 asks for ω = 4 rad/s > 3.64 (sideways), v = 0.2 (forward), and both at once.
    for (u, heading) in [([0.0, 0.2], 0.0), ([0.6, 0.0], 0.0), ([0.3, 0.3], 0.4), ([-0.15, 0.19], -2.0), ([0.19, -0.06], 1.1)] {
        let (v, w) = si_to_unicycle(u, heading, d, limits).unwrap();
        assert!(v.abs() <= limits.max_linear_velocity + 1e-15 && w.abs() <= limits.max_angular_velocity + 1e-12, "{u:?}: ({v}, {w})");
        let got = projection_velocity(v, w, heading, d);
        let cross = got[0] * u[1] - got[1] * u[0];
        let dot = got[0] * u[0] + got[1] * u[1];
        // Parallel (tolerance relative to |u|², rounding only) and in the same sense.
        assert!(cross.abs() < 1e-12 * (u[0] * u[0] + u[1] * u[1]) && dot > 0.0, "{u:?} at {heading}: {got:?}");
        // The binding limit is reached exactly: no more slowdown than needed.
        let at_limit = (v.abs() - limits.max_linear_velocity).abs() < 1e-12 || (w.abs() - limits.max_angular_velocity).abs() < 1e-9;
        assert!(at_limit, "{u:?}: ({v}, {w}) is below both limits");
    }
    // Clipping v and ω separately would have turned u = (0.3, 0.3) at θ = 0: v = 0.2, ω = 3.64
    // moves the point along (0.2, 0.18), not along (1, 1).
    let (v, w) = si_to_unicycle([0.3, 0.3], 0.0, d, limits).unwrap();
    assert!((v - w * d).abs() < 1e-12, "({v}, {w})");

    assert!(si_to_unicycle([f64::NAN, 0.0], 0.0, d, limits).is_err());
    assert!(si_to_unicycle([0.0, 0.0], f64::INFINITY, d, limits).is_err());
    assert!(si_to_unicycle([0.0, 0.0], 0.0, 0.0, limits).is_err());
}

#[test]
fn unicycle_robots_assemble_an_edge_through_the_mapping() {
    // Closed loop with Robotarium unicycle kinematics (Euler, dt = 0.033) instead of single
    // integrators: ω clipping makes the projection point track u only approximately, so the
    // safety distance gets a 1 cm tolerance here.
    let params = params_with_delta(0.5);
    let limits = UnicycleLimits::default();
    let d = params.projection_distance;
    let mut poses = vec![[-0.6, 0.1, 2.5], [0.6, -0.1, -1.0], [0.0, 0.02, 0.3]];
    let edges = [(0, 1)];
    let mut controllers: Vec<_> = (0..3)
        .map(|_| FcbfController::new(params).unwrap())
        .collect();
    let mut formed_at = None;
    for tick in 0..600 {
        let snapshot = poses.clone();
        for i in 0..3 {
            let out = controllers[i]
                .compute(i, &snapshot, &neighbours_of(&edges, i))
                .unwrap();
            let (v, w) = si_to_unicycle(out.u, snapshot[i][2], d, limits).unwrap();
            assert!(
                v.abs() <= limits.max_linear_velocity && w.abs() <= limits.max_angular_velocity
            );
            let pose = &mut poses[i];
            pose[0] += v * pose[2].cos() * DT;
            pose[1] += v * pose[2].sin() * DT;
            pose[2] += w * DT;
        }
        let points: Vec<_> = poses.iter().map(|&p| projection_point(p, d)).collect();
        for i in 0..3 {
            for j in i + 1..3 {
                let dist = squared_distance(points[i], points[j]).sqrt();
                assert!(
                    dist >= params.safety_radius - 0.01,
                    "robots {i},{j} at {dist} m, tick {tick}"
                );
            }
        }
        if formed_at.is_none() && squared_distance(points[0], points[1]).sqrt() <= params.delta {
            formed_at = Some(tick);
        }
    }
    assert!(formed_at.is_some(), "edge never assembled: {poses:?}");
}

#[test]
fn exact_min_norm_point_matches_clarabel_on_random_polygons() {
    // Independent method: clarabel's interior-point QP on the same rows. Random half-planes
    // (some through, some away from the origin, some making the set empty) inside the speed
    // octagon, as the controller builds them.
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let (mut solved, mut empty, mut at_origin) = (0, 0, 0);
    for case in 0..2000 {
        let mut rows: Vec<Row> = speed_rows(0.2).collect();
        for _ in 0..rng.gen_range(1..12) {
            let angle: f64 = rng.gen_range(0.0..2.0 * PI);
            let scale: f64 = rng.gen_range(0.1..50.0);
            rows.push(Row { a: [scale * angle.cos(), scale * angle.sin()], b: scale * rng.gen_range(-0.25..0.1), kind: RowKind::Hard });
        }
        let exact = min_norm_point(&rows);
        let reference = solve_qp(&rows, None).map(|(u, _)| u);
        match (exact, reference) {
            (Some(u), Some(v)) => {
                // Clarabel stops at gap and feasibility 1e-8: ‖u‖² within ~1e-8 of the optimum,
                // hence (‖u‖² is 2-strongly convex) u within ~1e-4 of it; the exact point is
                // feasible by construction.
                let diff = (u[0] - v[0]).hypot(u[1] - v[1]);
                let (nu, nv) = (u[0] * u[0] + u[1] * u[1], v[0] * v[0] + v[1] * v[1]);
                assert!(diff < 1e-4 && (nu - nv).abs() < 1e-7, "case {case}: exact {u:?}, clarabel {v:?}");
                assert!(rows.iter().all(|r| r.a[0] * u[0] + r.a[1] * u[1] - r.b <= 1e-7 * (1.0 + r.a[0].hypot(r.a[1]))), "case {case}: {u:?} infeasible");
                solved += 1;
                if u == [0.0, 0.0] {
                    at_origin += 1;
                }
            }
            (None, None) => empty += 1,
            (u, v) => panic!("case {case}: exact {u:?}, clarabel {v:?} on {rows:?}"),
        }
    }
    // The sample covers every kind of answer.
    assert!(solved > 200 && empty > 200 && at_origin > 20, "solved {solved}, empty {empty}, at the origin {at_origin}");
}
