//! Property tests of message validation against malformed input: every wire message type is
//! built from arbitrary bytes and from field-wise mutations of valid messages, and
//! `Validate::validate` must agree with an independent reference checker written here (which
//! lists every violated field instead of stopping at the first): `Ok` exactly when nothing is
//! violated, otherwise an error naming one of the violated fields, never a panic. Messages that
//! validate are checked for what consumers index with them; the epoch guard is checked against
//! a running maximum; and a stream of fuzzed fault reports through a real inbox delivers exactly
//! the valid ones, in order, and counts the rest.

use ipc_types::*;

use runtime::*;
use proptest::prelude::*;
use proptest::test_runner::{Config as RunnerConfig, TestRunner};
use std::sync::atomic::{AtomicU32, Ordering};

// ---------------------------------------------------------------------------------------------
// Reinterpreting bytes as messages

/// Field types for which every bit pattern is a valid value (no bool, char, enum or reference).
trait AnyBitPattern {}
impl AnyBitPattern for u8 {}
impl AnyBitPattern for u32 {}
impl AnyBitPattern for u64 {}
impl AnyBitPattern for u128 {}
impl AnyBitPattern for f64 {}
impl AnyBitPattern for RobotReadings {}
impl<T: AnyBitPattern, const N: usize> AnyBitPattern for [T; N] {}

fn any_bits<T: AnyBitPattern>(_: &T) {}

/// Compile-time evidence that every field of every message accepts any bit pattern: each
/// message is destructured exhaustively (a new field breaks the build here) and each field must
/// be `AnyBitPattern` (a `bool` or enum field would not compile).
#[allow(dead_code)]
fn every_field_accepts_every_bit_pattern(
    r: &RobotReadings,
    t: &WorldTick,
    w: &WorldTruth,
    v: &VelocityCommand,
    s: &SharedMeasurement,
    f: &FaultReport,
    a: &FaultAck,
    g: &DesiredGraph,
    st: &AgentStatus,
) {
    let RobotReadings { sensors_with_data, row_count, values } = r;
    (any_bits(sensors_with_data), any_bits(row_count), any_bits(values));
    let WorldTick { tick, time_s, robot_count, drone_count, flags, poses, readings, alive } = t;
    (any_bits(tick), any_bits(time_s), any_bits(robot_count), any_bits(drone_count));
    (any_bits(flags), any_bits(poses), any_bits(readings), any_bits(alive));
    let WorldTruth { tick, time_s, state_dim, state } = w;
    (any_bits(tick), any_bits(time_s), any_bits(state_dim), any_bits(state));
    let VelocityCommand { robot, tick, v, omega, epoch } = v;
    (any_bits(robot), any_bits(tick), any_bits(v), any_bits(omega), any_bits(epoch));
    let SharedMeasurement { robot, tick, epoch, sensors, row_count, values } = s;
    (any_bits(robot), any_bits(tick), any_bits(epoch), any_bits(sensors));
    (any_bits(row_count), any_bits(values));
    let FaultReport { robot, sensor, detected_tick, report_id } = f;
    (any_bits(robot), any_bits(sensor), any_bits(detected_tick), any_bits(report_id));
    let FaultAck { robot, sensor, report_id } = a;
    (any_bits(robot), any_bits(sensor), any_bits(report_id));
    let DesiredGraph { epoch, robot_count, adjacency, resources, alive, decided_tick, phase, last_verdict } = g;
    (any_bits(epoch), any_bits(robot_count), any_bits(adjacency), any_bits(resources));
    (any_bits(alive), any_bits(decided_tick), any_bits(phase), any_bits(last_verdict));
    let AgentStatus {
        robot,
        tick,
        epoch,
        healthy_sensors,
        oho,
        qp_fallback,
        lambda_min,
        neighbours_heard,
        estimate_dim,
        estimate,
        unacked_reports,
    } = st;
    (any_bits(robot), any_bits(tick), any_bits(epoch), any_bits(healthy_sensors), any_bits(oho));
    (any_bits(qp_fallback), any_bits(lambda_min), any_bits(neighbours_heard));
    (any_bits(estimate_dim), any_bits(estimate), any_bits(unacked_reports));
}

/// The wire messages, each shown above to consist of `AnyBitPattern` fields only.
trait PlainMessage: Copy {}
impl PlainMessage for WorldTick {}
impl PlainMessage for WorldTruth {}
impl PlainMessage for VelocityCommand {}
impl PlainMessage for SharedMeasurement {}
impl PlainMessage for FaultReport {}
impl PlainMessage for FaultAck {}
impl PlainMessage for DesiredGraph {}
impl PlainMessage for AgentStatus {}

/// A message read from `size_of::<T>()` pseudo-random bytes drawn from `seed`, as a receiver
/// would find it in shared memory written by a hostile or broken peer.
fn from_random_bytes<T: PlainMessage>(seed: u64) -> Box<T> {
    let mut rng = SplitMix(seed);
    let mut bytes = vec![0u8; std::mem::size_of::<T>()];
    for chunk in bytes.chunks_mut(8) {
        let word = rng.next().to_le_bytes();
        chunk.copy_from_slice(&word[..chunk.len()]);
    }
    // SAFETY: `bytes` holds exactly size_of::<T>() initialised bytes, T is plain `#[repr(C)]`
    // data whose every field accepts any bit pattern (checked at compile time above), and
    // read_unaligned has no alignment requirement.
    Box::new(unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

/// SplitMix64: a small deterministic generator driven by a proptest seed.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        if n == 0 { 0 } else { self.next() % n }
    }
    fn chance(&mut self, percent: u64) -> bool {
        self.below(100) < percent
    }
    fn finite(&mut self) -> f64 {
        (self.next() as i64 as f64) / (1u64 << 50) as f64
    }
    /// Any f64 at all, NaN and infinities included.
    fn any_f64(&mut self) -> f64 {
        match self.below(4) {
            0 => f64::NAN,
            1 => f64::INFINITY,
            2 => f64::NEG_INFINITY,
            _ => f64::from_bits(self.next()),
        }
    }
    fn mask128(&mut self, count: u32) -> u128 {
        let m = (self.next() as u128) << 64 | self.next() as u128;
        if count >= 128 { m } else { m & ((1u128 << count) - 1) }
    }
}

// ---------------------------------------------------------------------------------------------
// Run parameters and the reference checker

/// The run a message must fit, kept beside the `ValidationContext` built from it so that the
/// reference checker does not read the context under test.
#[derive(Debug, Clone)]
struct Run {
    robots: u32,
    sensors: u32,
    state_dim: u32,
    max_rows: u32,
    rows_per_sensor: Option<Vec<u32>>,
}

impl Run {
    fn ctx(&self) -> ValidationContext {
        let ctx = ValidationContext::new(self.robots, self.sensors, self.state_dim, self.max_rows).expect("parameters in range");
        match &self.rows_per_sensor {
            Some(rows) => ctx.with_rows_per_sensor(rows).expect("rows in range"),
            None => ctx,
        }
    }

    /// Rows a sensor mask must produce: an exact count with a rows table, else a range.
    fn rows_for(&self, mask: u32) -> (u32, u32) {
        if mask == 0 {
            return (0, 0);
        }
        match &self.rows_per_sensor {
            Some(rows) => {
                let exact = (0..self.sensors as usize).filter(|k| mask >> k & 1 == 1).map(|k| rows[k]).sum();
                (exact, exact)
            }
            None => (mask.count_ones(), self.max_rows),
        }
    }
}

fn run_strategy() -> impl Strategy<Value = Run> {
    let sizes = (
        prop_oneof![Just(1u32), Just(128u32), 1..=128u32],
        prop_oneof![Just(1u32), Just(32u32), 1..=32u32],
        prop_oneof![Just(1u32), Just(64u32), 1..=64u32],
        prop_oneof![Just(1u32), Just(64u32), 1..=64u32],
    );
    (sizes, any::<bool>(), any::<u64>()).prop_map(|((robots, sensors, state_dim, max_rows), table, seed)| {
        let mut rng = SplitMix(seed);
        let rows_per_sensor = table.then(|| (0..sensors).map(|_| 1 + rng.below(max_rows as u64) as u32).collect());
        Run { robots, sensors, state_dim, max_rows, rows_per_sensor }
    })
}

/// Every violated field of a message, named as `InvalidMessage::field` names it.
#[derive(Default, Debug)]
struct Violations(Vec<String>);

impl Violations {
    fn add(&mut self, field: impl Into<String>) {
        self.0.push(field.into());
    }
    fn mask(&mut self, field: &str, mask: u128, count: u32) {
        if count < 128 && mask >> count != 0 {
            self.add(field);
        }
    }
    fn finite(&mut self, field: &str, values: &[f64]) {
        for (i, v) in values.iter().enumerate() {
            if !v.is_finite() {
                self.add(format!("{field}[{i}]"));
            }
        }
    }
    fn scalar_finite(&mut self, field: &str, v: f64) {
        if !v.is_finite() {
            self.add(field);
        }
    }
    fn below(&mut self, field: &str, value: u32, limit: u32) {
        if value >= limit {
            self.add(field);
        }
    }
}

/// Reference check of a sensor mask, its row count and rows; `prefix` is prepended to fields.
fn check_rows(run: &Run, v: &mut Violations, prefix: &str, mask_field: &str, mask: u32, row_count: u32, values: &[f64; MAX_ROWS_PER_ROBOT]) {
    let f = |name: &str| format!("{prefix}{name}");
    if run.sensors < 32 && mask >> run.sensors != 0 {
        v.add(f(mask_field));
    }
    if row_count > run.max_rows {
        v.add(f("row_count"));
    }
    let (min, max) = run.rows_for(mask);
    if row_count < min || row_count > max {
        v.add(f("row_count"));
    }
    let used = (row_count as usize).min(MAX_ROWS_PER_ROBOT);
    v.finite(&f("values"), &values[..used]);
}

trait Reference: Validate + std::fmt::Debug {
    fn violations(&self, run: &Run) -> Violations;
}

impl Reference for WorldTick {
    fn violations(&self, run: &Run) -> Violations {
        let mut v = Violations::default();
        let n = run.robots as usize;
        v.scalar_finite("time_s", self.time_s);
        if self.robot_count != run.robots {
            v.add("robot_count");
        }
        if self.drone_count as usize > MAX_STATE / 3 {
            v.add("drone_count");
        }
        // The two flag bits, written out: the reference does not reuse the library's mask.
        if self.flags & !(1 | 2) != 0 {
            v.add("flags");
        }
        for (i, pose) in self.poses[..n].iter().enumerate() {
            for (c, x) in pose.iter().enumerate() {
                if !x.is_finite() {
                    v.add(format!("poses[{i}][{c}]"));
                }
            }
        }
        for (i, r) in self.readings[..n].iter().enumerate() {
            check_rows(run, &mut v, &format!("readings[{i}]."), "sensors_with_data", r.sensors_with_data, r.row_count, &r.values);
        }
        v.mask("alive", self.alive, run.robots);
        v
    }
}

impl Reference for WorldTruth {
    fn violations(&self, run: &Run) -> Violations {
        let mut v = Violations::default();
        v.scalar_finite("time_s", self.time_s);
        if self.state_dim != run.state_dim {
            v.add("state_dim");
        }
        v.finite("state", &self.state[..run.state_dim as usize]);
        v
    }
}

impl Reference for VelocityCommand {
    fn violations(&self, run: &Run) -> Violations {
        let mut v = Violations::default();
        v.below("robot", self.robot, run.robots);
        v.scalar_finite("v", self.v);
        v.scalar_finite("omega", self.omega);
        v
    }
}

impl Reference for SharedMeasurement {
    fn violations(&self, run: &Run) -> Violations {
        let mut v = Violations::default();
        v.below("robot", self.robot, run.robots);
        check_rows(run, &mut v, "", "sensors", self.sensors, self.row_count, &self.values);
        v
    }
}

impl Reference for FaultReport {
    fn violations(&self, run: &Run) -> Violations {
        let mut v = Violations::default();
        v.below("robot", self.robot, run.robots);
        v.below("sensor", self.sensor, run.sensors);
        v
    }
}

impl Reference for FaultAck {
    fn violations(&self, run: &Run) -> Violations {
        let mut v = Violations::default();
        v.below("robot", self.robot, run.robots);
        v.below("sensor", self.sensor, run.sensors);
        v
    }
}

impl Reference for DesiredGraph {
    fn violations(&self, run: &Run) -> Violations {
        let mut v = Violations::default();
        let n = run.robots as usize;
        if self.robot_count != run.robots {
            v.add("robot_count");
        }
        for i in 0..MAX_ROBOTS {
            let row = self.adjacency[i];
            // Rows of robots outside the team are empty; rows inside name team members only.
            let limit = if i < n { run.robots } else { 0 };
            v.mask(&format!("adjacency[{i}]"), row, limit);
            if row >> i & 1 == 1 {
                v.add(format!("adjacency[{i}]"));
            }
            for j in 0..MAX_ROBOTS {
                if row >> j & 1 == 1 && self.adjacency[j] >> i & 1 == 0 {
                    v.add("adjacency");
                }
            }
            let sensors = if i < n { run.sensors } else { 0 };
            v.mask(&format!("resources[{i}]"), self.resources[i] as u128, sensors);
        }
        v.mask("alive", self.alive, run.robots);
        if self.phase > 2 {
            v.add("phase");
        }
        if self.last_verdict > 3 {
            v.add("last_verdict");
        }
        v
    }
}

impl Reference for AgentStatus {
    fn violations(&self, run: &Run) -> Violations {
        let mut v = Violations::default();
        v.below("robot", self.robot, run.robots);
        v.mask("healthy_sensors", self.healthy_sensors as u128, run.sensors);
        if self.oho > 1 {
            v.add("oho");
        }
        if self.qp_fallback > 1 {
            v.add("qp_fallback");
        }
        v.scalar_finite("lambda_min", self.lambda_min);
        v.mask("neighbours_heard", self.neighbours_heard, run.robots);
        if self.estimate_dim > run.state_dim {
            v.add("estimate_dim");
        }
        let used = (self.estimate_dim as usize).min(MAX_STATE);
        v.finite("estimate", &self.estimate[..used]);
        v
    }
}

/// `validate` agrees with the reference: Ok exactly when nothing is violated, else an error
/// naming (in its field and its Display) one of the violated fields.
fn agrees_with_reference<T: Reference>(msg: &T, run: &Run) -> Result<(), TestCaseError> {
    let expected = msg.violations(run);
    match msg.validate(&run.ctx()) {
        Ok(()) => prop_assert!(expected.0.is_empty(), "accepted a message violating {:?}", expected.0),
        Err(e) => {
            prop_assert!(!expected.0.is_empty(), "rejected a valid message: {e}");
            prop_assert!(expected.0.iter().any(|f| f == e.field()), "error names `{}`, violated fields are {:?}", e.field(), expected.0);
            let text = e.to_string();
            prop_assert!(text.contains(&format!("`{}`", e.field())), "Display {text:?} does not name the field");
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Valid messages built from scratch

/// Random valid readings (a mask whose rows fit, finite rows) with garbage in the unused tail.
fn valid_rows(run: &Run, rng: &mut SplitMix) -> (u32, Vec<f64>) {
    let mut mask = 0u32;
    let mut rows = 0u32;
    for k in 0..run.sensors {
        if !rng.chance(40) {
            continue;
        }
        let need = match &run.rows_per_sensor {
            Some(table) => table[k as usize],
            None => 1,
        };
        if rows + need <= run.max_rows {
            mask |= 1 << k;
            rows += need;
        }
    }
    let (min, max) = run.rows_for(mask);
    let count = min + rng.below((max - min) as u64 + 1) as u32;
    (mask, (0..count).map(|_| rng.finite()).collect())
}

fn valid_readings(run: &Run, rng: &mut SplitMix) -> RobotReadings {
    let mut r = RobotReadings::zeroed();
    let (mask, rows) = valid_rows(run, rng);
    r.set(mask, &rows).expect("rows fit");
    for x in &mut r.values[rows.len()..] {
        *x = rng.any_f64(); // unused entries are not part of the message
    }
    r
}

fn valid_tick(run: &Run, rng: &mut SplitMix) -> Box<WorldTick> {
    let mut t = Box::new(WorldTick::zeroed());
    let n = run.robots as usize;
    t.tick = rng.next();
    t.time_s = rng.finite();
    t.robot_count = run.robots;
    t.drone_count = rng.below(MAX_STATE as u64 / 3 + 1) as u32;
    t.flags = rng.below(4) as u32;
    for i in 0..MAX_ROBOTS {
        if i < n {
            t.poses[i] = [rng.finite(), rng.finite(), rng.finite()];
            t.readings[i] = valid_readings(run, rng);
        } else {
            t.poses[i] = [rng.any_f64(), rng.any_f64(), rng.any_f64()];
            t.readings[i].row_count = rng.next() as u32;
            t.readings[i].sensors_with_data = rng.next() as u32;
        }
    }
    t.alive = rng.mask128(run.robots);
    t
}

fn valid_truth(run: &Run, rng: &mut SplitMix) -> Box<WorldTruth> {
    let mut w = Box::new(WorldTruth::zeroed());
    w.tick = rng.next();
    w.time_s = rng.finite();
    let state: Vec<f64> = (0..run.state_dim).map(|_| rng.finite()).collect();
    w.set_state(&state).expect("state fits");
    for x in &mut w.state[state.len()..] {
        *x = rng.any_f64();
    }
    w
}

fn valid_command(run: &Run, rng: &mut SplitMix) -> Box<VelocityCommand> {
    Box::new(VelocityCommand {
        robot: rng.below(run.robots as u64) as u32,
        tick: rng.next(),
        v: rng.finite(),
        omega: rng.finite(),
        epoch: rng.next(),
    })
}

fn valid_share(run: &Run, rng: &mut SplitMix) -> Box<SharedMeasurement> {
    let mut m = Box::new(SharedMeasurement::zeroed());
    m.robot = rng.below(run.robots as u64) as u32;
    m.tick = rng.next();
    m.epoch = rng.next();
    let (mask, rows) = valid_rows(run, rng);
    m.set_rows(mask, &rows).expect("rows fit");
    for x in &mut m.values[rows.len()..] {
        *x = rng.any_f64();
    }
    m
}

fn valid_report(run: &Run, rng: &mut SplitMix) -> Box<FaultReport> {
    Box::new(FaultReport {
        robot: rng.below(run.robots as u64) as u32,
        sensor: rng.below(run.sensors as u64) as u32,
        detected_tick: rng.next(),
        report_id: rng.next(),
    })
}

fn valid_ack(run: &Run, rng: &mut SplitMix) -> Box<FaultAck> {
    Box::new(FaultAck {
        robot: rng.below(run.robots as u64) as u32,
        sensor: rng.below(run.sensors as u64) as u32,
        report_id: rng.next(),
    })
}

fn valid_graph(run: &Run, rng: &mut SplitMix) -> Box<DesiredGraph> {
    let mut g = Box::new(DesiredGraph::zeroed());
    let n = run.robots as usize;
    g.epoch = rng.next();
    g.robot_count = run.robots;
    let density = rng.below(101);
    for i in 0..n {
        for j in i + 1..n {
            if rng.chance(density) {
                assert!(g.set_edge(i, j, true));
            }
        }
        g.resources[i] = rng.mask128(run.sensors) as u32;
    }
    g.alive = rng.mask128(run.robots);
    g.decided_tick = rng.next();
    g.phase = rng.below(3) as u32;
    g.last_verdict = rng.below(4) as u32;
    g
}

fn valid_status(run: &Run, rng: &mut SplitMix) -> Box<AgentStatus> {
    let mut s = Box::new(AgentStatus::zeroed());
    s.robot = rng.below(run.robots as u64) as u32;
    s.tick = rng.next();
    s.epoch = rng.next();
    s.healthy_sensors = rng.mask128(run.sensors) as u32;
    s.oho = rng.below(2) as u8;
    s.qp_fallback = rng.below(2) as u8;
    s.lambda_min = rng.finite();
    s.neighbours_heard = rng.mask128(run.robots);
    let dim = rng.below(run.state_dim as u64 + 1) as usize;
    let estimate: Vec<f64> = (0..dim).map(|_| rng.finite()).collect();
    s.set_estimate(&estimate).expect("estimate fits");
    for x in &mut s.estimate[dim..] {
        *x = rng.any_f64();
    }
    s.unacked_reports = rng.next() as u32;
    s
}

// ---------------------------------------------------------------------------------------------
// Field-wise mutations

/// One mutation: which field (`selector`), which element (`index`), and the new value, drawn
/// from `kind` (a hostile or boundary value) and `raw` (random bits).
#[derive(Debug, Clone, Copy)]
struct Mutation {
    selector: u8,
    index: u16,
    kind: u8,
    raw: u64,
}

fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    prop::collection::vec(
        (any::<u8>(), any::<u16>(), 0u8..10, any::<u64>()).prop_map(|(selector, index, kind, raw)| Mutation { selector, index, kind, raw }),
        1..5,
    )
}

impl Mutation {
    fn f64(&self) -> f64 {
        match self.kind {
            0 | 1 => f64::NAN,
            2 => f64::INFINITY,
            3 => f64::NEG_INFINITY,
            4 => f64::from_bits(self.raw),
            5 => f64::MAX,
            6 => -0.0,
            _ => (self.raw as i64 as f64) * 1e-9, // a different finite value: still valid
        }
    }
    /// A count or id around `limit` (the run's size), or random.
    fn u32(&self, limit: u32) -> u32 {
        match self.kind {
            0 => limit.saturating_sub(1),
            1 => limit,
            2 => limit.saturating_add(1),
            3 => u32::MAX,
            4 => 0,
            5 => (self.raw % 300) as u32,
            _ => self.raw as u32,
        }
    }
    fn u64(&self) -> u64 {
        match self.kind {
            0 => 0,
            1 => u64::MAX,
            _ => self.raw,
        }
    }
    /// A mask with one bit flipped (at `index`, possibly beyond the run) or random bits.
    fn mask128(&self, old: u128) -> u128 {
        match self.kind {
            0..=5 => old ^ (1u128 << (self.index % 128)),
            6 => 0,
            7 => u128::MAX,
            _ => (self.raw as u128) << 64 | self.raw.rotate_left(17) as u128,
        }
    }
    fn mask32(&self, old: u32) -> u32 {
        match self.kind {
            0..=5 => old ^ (1u32 << (self.index % 32)),
            6 => 0,
            7 => u32::MAX,
            _ => self.raw as u32,
        }
    }
    fn at(&self, len: usize) -> usize {
        self.index as usize % len
    }
}

/// Mutates the readings fields (mask, row count, one row).
fn mutate_rows(m: &Mutation, mask: &mut u32, row_count: &mut u32, values: &mut [f64; MAX_ROWS_PER_ROBOT], run: &Run) {
    match m.selector / 4 % 3 {
        0 => *mask = m.mask32(*mask),
        1 => *row_count = m.u32(run.max_rows),
        _ => values[m.at(MAX_ROWS_PER_ROBOT)] = m.f64(),
    }
}

trait Mutate {
    fn mutate(&mut self, m: &Mutation, run: &Run);
}

impl Mutate for WorldTick {
    fn mutate(&mut self, m: &Mutation, run: &Run) {
        // Mostly robots inside the team, where every field is used.
        let robot = if m.kind % 3 == 0 { m.at(MAX_ROBOTS) } else { m.at(run.robots as usize) };
        match m.selector % 9 {
            0 => self.tick = m.u64(),
            1 => self.time_s = m.f64(),
            2 => self.robot_count = m.u32(run.robots),
            3 => self.drone_count = m.u32(MAX_STATE as u32 / 3),
            4 => self.flags = m.u32(4),
            5 => self.poses[robot][m.raw as usize % 3] = m.f64(),
            6 | 7 => {
                let r = &mut self.readings[robot];
                mutate_rows(m, &mut r.sensors_with_data, &mut r.row_count, &mut r.values, run);
            }
            _ => self.alive = m.mask128(self.alive),
        }
    }
}

impl Mutate for WorldTruth {
    fn mutate(&mut self, m: &Mutation, run: &Run) {
        match m.selector % 4 {
            0 => self.tick = m.u64(),
            1 => self.time_s = m.f64(),
            2 => self.state_dim = m.u32(run.state_dim),
            _ => self.state[m.at(run.state_dim as usize + 1).min(MAX_STATE - 1)] = m.f64(),
        }
    }
}

impl Mutate for VelocityCommand {
    fn mutate(&mut self, m: &Mutation, run: &Run) {
        match m.selector % 5 {
            0 => self.robot = m.u32(run.robots),
            1 => self.tick = m.u64(),
            2 => self.v = m.f64(),
            3 => self.omega = m.f64(),
            _ => self.epoch = m.u64(),
        }
    }
}

impl Mutate for SharedMeasurement {
    fn mutate(&mut self, m: &Mutation, run: &Run) {
        match m.selector % 5 {
            0 => self.robot = m.u32(run.robots),
            1 => self.tick = m.u64(),
            2 => self.epoch = m.u64(),
            _ => mutate_rows(m, &mut self.sensors, &mut self.row_count, &mut self.values, run),
        }
    }
}

impl Mutate for FaultReport {
    fn mutate(&mut self, m: &Mutation, run: &Run) {
        match m.selector % 4 {
            0 => self.robot = m.u32(run.robots),
            1 => self.sensor = m.u32(run.sensors),
            2 => self.detected_tick = m.u64(),
            _ => self.report_id = m.u64(),
        }
    }
}

impl Mutate for FaultAck {
    fn mutate(&mut self, m: &Mutation, run: &Run) {
        match m.selector % 3 {
            0 => self.robot = m.u32(run.robots),
            1 => self.sensor = m.u32(run.sensors),
            _ => self.report_id = m.u64(),
        }
    }
}

impl Mutate for DesiredGraph {
    fn mutate(&mut self, m: &Mutation, run: &Run) {
        let i = if m.kind % 3 == 0 { m.at(MAX_ROBOTS) } else { m.at(run.robots as usize) };
        match m.selector % 8 {
            0 => self.epoch = m.u64(),
            1 => self.robot_count = m.u32(run.robots),
            // One half of an edge (asymmetry), a self-loop, or a bit beyond the team.
            2 | 3 => self.adjacency[i] = m.mask128(self.adjacency[i]),
            4 => self.resources[i] = m.mask32(self.resources[i]),
            5 => self.alive = m.mask128(self.alive),
            6 => self.phase = m.u32(3),
            _ => self.last_verdict = m.u32(4),
        }
    }
}

impl Mutate for AgentStatus {
    fn mutate(&mut self, m: &Mutation, run: &Run) {
        match m.selector % 10 {
            0 => self.robot = m.u32(run.robots),
            1 => self.healthy_sensors = m.mask32(self.healthy_sensors),
            2 => self.oho = m.u32(2) as u8,
            3 => self.qp_fallback = m.u32(2) as u8,
            4 => self.lambda_min = m.f64(),
            5 => self.neighbours_heard = m.mask128(self.neighbours_heard),
            6 => self.estimate_dim = m.u32(run.state_dim),
            7 => self.estimate[m.at(MAX_STATE)] = m.f64(),
            8 => self.tick = m.u64(),
            _ => self.unacked_reports = m.u32(0),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// What consumers index with a message that validated

/// Accessors of any message, valid or not, stay in range (they clamp hostile counts).
fn accessors_never_panic(t: &WorldTick, w: &WorldTruth, s: &SharedMeasurement, g: &DesiredGraph, st: &AgentStatus) {
    for r in &t.readings {
        assert!(r.values().len() <= MAX_ROWS_PER_ROBOT);
    }
    assert!(w.state().len() <= MAX_STATE);
    assert!(s.values().len() <= MAX_ROWS_PER_ROBOT);
    assert!(st.estimate().len() <= MAX_STATE);
    for (i, j) in [(0, 0), (127, 127), (128, 0), (0, 128), (usize::MAX, 3)] {
        let _ = g.has_edge(i, j);
    }
    let _ = (g.phase(), g.last_verdict());
}

/// The slices and indices consumers take from a message that validated: all within the run.
fn consumer_indices_in_range(run: &Run, t: &WorldTick, w: &WorldTruth, s: &SharedMeasurement, g: &DesiredGraph, st: &AgentStatus, c: &VelocityCommand, f: &FaultReport, a: &FaultAck) -> Result<(), TestCaseError> {
    let n = run.robots as usize;
    let ctx = run.ctx();
    if t.validate(&ctx).is_ok() {
        prop_assert_eq!(t.robot_count as usize, n);
        for r in &t.readings[..n] {
            // A robot reads its own rows as `values()`: exactly the rows its mask produces.
            prop_assert_eq!(r.values().len(), r.row_count as usize);
            let (min, max) = run.rows_for(r.sensors_with_data);
            prop_assert!((min..=max).contains(&(r.values().len() as u32)));
            prop_assert!(r.values().iter().all(|v| v.is_finite()));
            prop_assert!(run.sensors == 32 || r.sensors_with_data >> run.sensors == 0);
        }
        prop_assert!(t.poses[..n].iter().flatten().all(|v| v.is_finite()));
        prop_assert!(n == 128 || t.alive >> n == 0);
    }
    if w.validate(&ctx).is_ok() {
        prop_assert_eq!(w.state().len(), run.state_dim as usize);
        prop_assert!(w.state().iter().all(|v| v.is_finite()));
    }
    if s.validate(&ctx).is_ok() {
        prop_assert!((s.robot as usize) < n, "robot indexes per-robot tables and shifts a u128");
        prop_assert_eq!(s.values().len(), s.row_count as usize);
        let (min, max) = run.rows_for(s.sensors);
        prop_assert!((min..=max).contains(&(s.values().len() as u32)));
        prop_assert!(s.values().iter().all(|v| v.is_finite()));
    }
    if g.validate(&ctx).is_ok() {
        prop_assert_eq!(g.robot_count as usize, n);
        for i in 0..MAX_ROBOTS {
            let mut row = g.adjacency[i];
            while row != 0 {
                let j = row.trailing_zeros() as usize;
                row &= row - 1;
                prop_assert!(i < n && j < n && i != j && g.has_edge(j, i), "edge {i}-{j} outside the team or one-sided");
            }
        }
        prop_assert!(g.resources[..n].iter().all(|m| run.sensors == 32 || m >> run.sensors == 0));
        prop_assert!(g.phase().is_ok() && g.last_verdict().is_ok());
    }
    if st.validate(&ctx).is_ok() {
        prop_assert!((st.robot as usize) < n);
        prop_assert_eq!(st.estimate().len(), st.estimate_dim as usize);
        prop_assert!(st.estimate().len() <= run.state_dim as usize);
        prop_assert!(st.oho <= 1 && st.qp_fallback <= 1);
    }
    if c.validate(&ctx).is_ok() {
        prop_assert!((c.robot as usize) < n && c.v.is_finite() && c.omega.is_finite());
    }
    for (robot, sensor, ok) in [(f.robot, f.sensor, f.validate(&ctx).is_ok()), (a.robot, a.sensor, a.validate(&ctx).is_ok())] {
        if ok {
            // Fault handling indexes Γ by robot and shifts a u32 sensor mask by the sensor.
            prop_assert!((robot as usize) < n && sensor < run.sensors && sensor < 32);
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Properties

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    /// Random bytes reinterpreted as each message: never a panic, the verdict of the reference.
    #[test]
    fn random_bytes_are_rejected_or_accepted_as_the_reference_says(run in run_strategy(), seed in any::<u64>()) {
        agrees_with_reference(&*from_random_bytes::<WorldTick>(seed), &run)?;
        agrees_with_reference(&*from_random_bytes::<WorldTruth>(seed), &run)?;
        agrees_with_reference(&*from_random_bytes::<VelocityCommand>(seed), &run)?;
        agrees_with_reference(&*from_random_bytes::<SharedMeasurement>(seed), &run)?;
        agrees_with_reference(&*from_random_bytes::<FaultReport>(seed), &run)?;
        agrees_with_reference(&*from_random_bytes::<FaultAck>(seed), &run)?;
        agrees_with_reference(&*from_random_bytes::<DesiredGraph>(seed), &run)?;
        agrees_with_reference(&*from_random_bytes::<AgentStatus>(seed), &run)?;
        let (t, w, s, g, st) = (from_random_bytes::<WorldTick>(seed), from_random_bytes::<WorldTruth>(seed), from_random_bytes::<SharedMeasurement>(seed), from_random_bytes::<DesiredGraph>(seed), from_random_bytes::<AgentStatus>(seed));
        accessors_never_panic(&t, &w, &s, &g, &st);
    }

    /// Random small integers (ids, counts, masks near the run's sizes) reach the checks that
    /// random 32-bit words almost never pass, e.g. a matching robot_count followed by bad rows.
    #[test]
    fn small_random_fields_agree_with_the_reference(run in run_strategy(), seed in any::<u64>()) {
        let mut rng = SplitMix(seed);
        let small = |rng: &mut SplitMix, limit: u32| match rng.below(4) { 0 => limit, 1 => limit.saturating_sub(1), _ => rng.below(limit as u64 + 2) as u32 };
        let mut share = SharedMeasurement::zeroed();
        share.robot = small(&mut rng, run.robots);
        share.sensors = rng.mask128(run.sensors + 1) as u32;
        share.row_count = small(&mut rng, run.max_rows);
        for x in &mut share.values {
            *x = if rng.chance(2) { rng.any_f64() } else { rng.finite() };
        }
        agrees_with_reference(&share, &run)?;
        let mut status = AgentStatus::zeroed();
        status.robot = small(&mut rng, run.robots);
        let extra = rng.below(2) as u32;
        status.healthy_sensors = rng.mask128(run.sensors + extra) as u32;
        status.oho = rng.below(3) as u8;
        status.qp_fallback = rng.below(3) as u8;
        status.lambda_min = if rng.chance(10) { rng.any_f64() } else { rng.finite() };
        let extra = rng.below(2) as u32;
        status.neighbours_heard = rng.mask128(run.robots + extra);
        status.estimate_dim = small(&mut rng, run.state_dim);
        for x in &mut status.estimate {
            *x = if rng.chance(2) { rng.any_f64() } else { rng.finite() };
        }
        agrees_with_reference(&status, &run)?;
        let mut graph = DesiredGraph::zeroed();
        graph.robot_count = if rng.chance(90) { run.robots } else { small(&mut rng, run.robots) };
        for i in 0..(run.robots as usize + 1).min(MAX_ROBOTS) {
            graph.adjacency[i] = if rng.chance(50) { 0 } else { 1u128 << rng.below(run.robots as u64 + 1).min(127) };
        }
        graph.phase = rng.below(4) as u32;
        graph.last_verdict = rng.below(5) as u32;
        agrees_with_reference(&graph, &run)?;
    }

    /// Valid messages built from scratch (with garbage in every unused entry) always pass, and
    /// what consumers index with them is in range.
    #[test]
    fn valid_messages_pass_and_index_in_range(run in run_strategy(), seed in any::<u64>()) {
        let mut rng = SplitMix(seed);
        let ctx = run.ctx();
        let (t, w, c, s) = (valid_tick(&run, &mut rng), valid_truth(&run, &mut rng), valid_command(&run, &mut rng), valid_share(&run, &mut rng));
        let (f, a, g, st) = (valid_report(&run, &mut rng), valid_ack(&run, &mut rng), valid_graph(&run, &mut rng), valid_status(&run, &mut rng));
        prop_assert_eq!(t.validate(&ctx), Ok(()));
        prop_assert_eq!(w.validate(&ctx), Ok(()));
        prop_assert_eq!(c.validate(&ctx), Ok(()));
        prop_assert_eq!(s.validate(&ctx), Ok(()));
        prop_assert_eq!(f.validate(&ctx), Ok(()));
        prop_assert_eq!(a.validate(&ctx), Ok(()));
        prop_assert_eq!(g.validate(&ctx), Ok(()));
        prop_assert_eq!(st.validate(&ctx), Ok(()));
        // The builders are independent of the reference; both must call these valid.
        for v in [t.violations(&run), w.violations(&run), c.violations(&run), s.violations(&run), f.violations(&run), a.violations(&run), g.violations(&run), st.violations(&run)] {
            prop_assert!(v.0.is_empty(), "{:?}", v.0);
        }
        consumer_indices_in_range(&run, &t, &w, &s, &g, &st, &c, &f, &a)?;
    }

    /// Field-wise mutations of valid messages (NaN/inf floats, out-of-range ids and counts,
    /// row_count beyond the mask or the capacity, mask bits beyond the run, one-sided edges,
    /// unknown enum values): the verdict and the named field agree with the reference, and any
    /// message still accepted is safe for its consumers.
    #[test]
    fn mutated_messages_agree_with_the_reference(run in run_strategy(), seed in any::<u64>(), muts in mutations()) {
        let mut rng = SplitMix(seed);
        let (mut t, mut w, mut c, mut s) = (valid_tick(&run, &mut rng), valid_truth(&run, &mut rng), valid_command(&run, &mut rng), valid_share(&run, &mut rng));
        let (mut f, mut a, mut g, mut st) = (valid_report(&run, &mut rng), valid_ack(&run, &mut rng), valid_graph(&run, &mut rng), valid_status(&run, &mut rng));
        for m in &muts {
            t.mutate(m, &run);
            w.mutate(m, &run);
            c.mutate(m, &run);
            s.mutate(m, &run);
            f.mutate(m, &run);
            a.mutate(m, &run);
            g.mutate(m, &run);
            st.mutate(m, &run);
        }
        agrees_with_reference(&*t, &run)?;
        agrees_with_reference(&*w, &run)?;
        agrees_with_reference(&*c, &run)?;
        agrees_with_reference(&*s, &run)?;
        agrees_with_reference(&*f, &run)?;
        agrees_with_reference(&*a, &run)?;
        agrees_with_reference(&*g, &run)?;
        agrees_with_reference(&*st, &run)?;
        accessors_never_panic(&t, &w, &s, &g, &st);
        consumer_indices_in_range(&run, &t, &w, &s, &g, &st, &c, &f, &a)?;
    }

    /// Epochs in any order (repeats, going backwards): the guard accepts exactly those newer
    /// than every epoch accepted before, and says why it refuses the others.
    #[test]
    fn epoch_guard_accepts_exactly_the_strictly_increasing_epochs(epochs in prop::collection::vec(prop_oneof![0u64..20, any::<u64>(), Just(u64::MAX)], 0..60)) {
        let mut guard = EpochGuard::new();
        let mut newest: Option<u64> = None;
        for &e in &epochs {
            let checked = guard.check(e);
            prop_assert_eq!(guard.latest(), newest, "check records nothing");
            let result = guard.accept(e);
            prop_assert_eq!(checked, result);
            match newest {
                Some(latest) if e < latest => prop_assert_eq!(result, Err(StaleEpoch::Older { received: e, latest })),
                Some(latest) if e == latest => prop_assert_eq!(result, Err(StaleEpoch::Repeated { received: e })),
                _ => {
                    prop_assert_eq!(result, Ok(()));
                    newest = Some(e);
                }
            }
            if let Err(refused) = result {
                prop_assert!(refused.to_string().contains(&e.to_string()));
            }
            prop_assert_eq!(guard.latest(), newest);
        }
    }
}

/// Contexts outside the wire format's limits are refused with the parameter named.
#[test]
fn impossible_contexts_are_refused_naming_the_parameter() {
    let mut runner = TestRunner::new(RunnerConfig { cases: 128, failure_persistence: None, ..RunnerConfig::default() });
    runner
        .run(&(any::<u32>(), any::<u32>(), any::<u32>(), any::<u32>(), prop::collection::vec(any::<u32>(), 0..40)), |(r, s, d, m, rows)| {
            let expected = [("robot_count", r, MAX_ROBOTS), ("sensor_count", s, MAX_SENSORS), ("state_dim", d, MAX_STATE), ("max_rows_per_robot", m, MAX_ROWS_PER_ROBOT)]
                .into_iter()
                .find(|(_, v, max)| *v == 0 || *v as usize > *max);
            match (ValidationContext::new(r, s, d, m), expected) {
                (Ok(ctx), None) => {
                    let with = ctx.with_rows_per_sensor(&rows);
                    let rows_ok = rows.len() == s as usize && rows.iter().all(|&k| (1..=m).contains(&k));
                    prop_assert_eq!(with.is_ok(), rows_ok, "rows {:?} for {} sensors of at most {} rows", rows, s, m);
                    if let Err(e) = with {
                        prop_assert!(e.field.starts_with("rows_per_sensor"), "{}", e);
                    }
                }
                (Err(e), Some((field, value, _))) => {
                    prop_assert_eq!(e.field, field);
                    prop_assert_eq!(e.value, value as u64);
                    prop_assert!(e.to_string().contains(field));
                }
                (got, want) => prop_assert!(false, "context ({r}, {s}, {d}, {m}): got {got:?}, expected an error for {want:?}"),
            }
            Ok(())
        })
        .unwrap();
}

// ---------------------------------------------------------------------------------------------
// Through a real inbox: counted drops, no lost fault

fn unique_prefix() -> String {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.subsec_nanos()).unwrap_or(0);
    format!("fz{}x{}x{}", std::process::id(), COUNTER.fetch_add(1, Ordering::Relaxed), nanos)
}

/// Removes the run's files from shared memory on drop (declared before the node, so it runs
/// after the node is gone, also when an assertion fails).
struct RunFiles(String);

impl Drop for RunFiles {
    fn drop(&mut self) {
        let Ok(file_prefix) = iceoryx2_file_prefix(&self.0) else { return };
        for dir in ["/dev/shm", "/tmp/iceoryx2"] {
            for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
                if e.file_name().to_string_lossy().starts_with(&file_prefix) && e.path().is_file() {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }
}

/// Batches of fault reports, some malformed, sent by a peer that skips validation: the inbox
/// delivers every valid one in order (no fault lost), drops and counts every other one, and an
/// `Outbox` refuses to send exactly the malformed ones.
#[test]
fn fuzzed_fault_reports_through_an_inbox_are_delivered_or_counted() {
    const ROBOTS: u32 = 5;
    const SENSORS: u32 = 3;
    let run = Run { robots: ROBOTS, sensors: SENSORS, state_dim: 6, max_rows: 8, rows_per_sensor: None };
    let ctx = run.ctx();
    let prefix = unique_prefix();
    let _files = RunFiles(prefix.clone());
    let config = iceoryx2_config(&prefix, ROBOTS).expect("config");
    let names = ServiceNames::new(&prefix).expect("names");
    let node = create_node(&config, "fuzz").expect("node");
    let inbox = Inbox::<FaultReport>::create(&node, &names, &ctx).expect("inbox");
    let raw = open_publish_subscribe::<FaultReport>(&node, names.publish_subscribe(Channel::FaultReport), &pubsub_qos(Channel::FaultReport, ROBOTS)).expect("raw service");
    let publisher = raw.publisher_builder().create().expect("raw publisher");
    let outbox = std::cell::RefCell::new(Outbox::<FaultReport>::create(&node, &names, &ctx).expect("outbox"));
    let report = (0u32..ROBOTS + 3, 0u32..SENSORS + 3, any::<u64>(), any::<u64>()).prop_map(|(robot, sensor, detected_tick, report_id)| FaultReport { robot, sensor, detected_tick, report_id });
    // The subscriber's queue holds 16 reports: one batch per drain.
    let mut runner = TestRunner::new(RunnerConfig { cases: 24, failure_persistence: None, ..RunnerConfig::default() });
    let totals = std::cell::RefCell::new(InboxStats::default());
    runner
        .run(&prop::collection::vec(report, 0..=16), |batch| {
            for r in &batch {
                publisher.send_copy(*r).expect("raw send");
            }
            let mut got = Vec::new();
            inbox.drain(&ctx, |r| got.push(*r));
            let valid: Vec<FaultReport> = batch.iter().copied().filter(|r| r.violations(&run).0.is_empty()).collect();
            prop_assert_eq!(&got, &valid);
            let stats = inbox.stats();
            let before = totals.borrow().clone();
            prop_assert_eq!(stats.received - before.received, batch.len() as u64);
            prop_assert_eq!(stats.delivered - before.delivered, valid.len() as u64);
            prop_assert_eq!(stats.invalid - before.invalid, (batch.len() - valid.len()) as u64);
            prop_assert_eq!(stats.receive_errors, 0);
            if valid.len() < batch.len() {
                let field = stats.last_invalid.as_ref().map(|e| e.field().to_string());
                prop_assert!(matches!(field.as_deref(), Some("robot" | "sensor")), "{:?}", field);
            }
            for r in &batch {
                prop_assert_eq!(outbox.borrow_mut().send(r).is_ok(), r.violations(&run).0.is_empty());
            }
            let mut echoed = Vec::new();
            inbox.drain(&ctx, |r| echoed.push(*r));
            prop_assert_eq!(&echoed, &valid, "the outbox sends the valid ones only");
            *totals.borrow_mut() = inbox.stats();
            Ok(())
        })
        .unwrap();
}
