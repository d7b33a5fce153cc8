//! Launch files: the TOML description of a process set, validated on load and expanded into
//! concrete [`ProcessSpec`]s for the [`crate::supervisor`].
//!
//! ```toml
//! [supervisor]
//! grace_period_s = 2.0          # SIGTERM -> SIGKILL escalation on shutdown
//! readiness_timeout_s = 10.0    # default per process
//! robot_lost_grace_s = 3.0      # optional, passed through for the base station
//!
//! [[process]]
//! name = "world"
//! command = "process_sim"       # resolved against the binary directory, or absolute
//! args = ["--run-dir", "{run_dir}"]
//!
//! [[process]]
//! name = "agent-{robot}"        # expanded once per robot id
//! for_each = "robot"
//! command = "robot_agent"
//! args = ["--robot", "{robot}"]
//! restart = "on-failure"
//! ```
//!
//! Strings in `name`, `command`, `args` and `env` values may hold `{placeholder}`s; `{{` and `}}`
//! stand for literal braces. Placeholders are checked for syntax on load and substituted by
//! [`LaunchFile::expand`], where a placeholder without a value is an error naming it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::Deserialize;

/// The placeholder a `for_each = "robot"` process gets per instance.
pub const ROBOT_PLACEHOLDER: &str = "robot";

/// Environment variable prefix the supervisor reserves for its own protocol variables.
pub const RESERVED_ENV_PREFIX: &str = "RESMON_";

/// What went wrong with a launch file; every variant names the file, field or placeholder.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("cannot read launch file {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("launch file {origin}: {message}")]
    Parse { origin: String, message: String },
    #[error("launch file: {field}: {message}")]
    Invalid { field: String, message: String },
    #[error("launch file: {field}: unknown placeholder `{{{placeholder}}}` (known: {known})")]
    UnknownPlaceholder {
        field: String,
        placeholder: String,
        known: String,
    },
    #[error("launch file: duplicate process name `{name}`")]
    DuplicateName { name: String },
}

type Result<T> = std::result::Result<T, LaunchError>;

/// The `[supervisor]` table.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SupervisorSettings {
    /// Time between SIGTERM and SIGKILL for each process on shutdown.
    #[serde(default = "default_grace_period_s")]
    pub grace_period_s: f64,
    /// Readiness deadline for processes that do not set their own.
    #[serde(default = "default_readiness_timeout_s")]
    pub readiness_timeout_s: f64,
    /// How long the base station waits before declaring a silent robot lost; not used by the
    /// supervisor itself.
    #[serde(default)]
    pub robot_lost_grace_s: Option<f64>,
}

fn default_grace_period_s() -> f64 {
    2.0
}
fn default_readiness_timeout_s() -> f64 {
    10.0
}

impl Default for SupervisorSettings {
    fn default() -> Self {
        Self {
            grace_period_s: default_grace_period_s(),
            readiness_timeout_s: default_readiness_timeout_s(),
            robot_lost_grace_s: None,
        }
    }
}

impl SupervisorSettings {
    /// The validated grace period.
    pub fn grace_period(&self) -> Result<Duration> {
        seconds(
            "supervisor.grace_period_s",
            self.grace_period_s,
            Bound::NonNegative,
        )
    }

    /// The validated default readiness deadline.
    pub fn readiness_timeout(&self) -> Result<Duration> {
        seconds(
            "supervisor.readiness_timeout_s",
            self.readiness_timeout_s,
            Bound::Positive,
        )
    }

    /// The validated lost-robot grace, if set.
    pub fn robot_lost_grace(&self) -> Result<Option<Duration>> {
        self.robot_lost_grace_s
            .map(|s| seconds("supervisor.robot_lost_grace_s", s, Bound::NonNegative))
            .transpose()
    }

    fn validate(&self) -> Result<()> {
        self.grace_period()?;
        self.readiness_timeout()?;
        self.robot_lost_grace()?;
        Ok(())
    }
}

/// When the supervisor restarts a process that has ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never restart.
    Never,
    /// Restart after a non-zero exit, a death by signal, or a readiness/liveness timeout.
    OnFailure,
    /// Restart after any exit, including a clean one.
    Always,
}

/// What a template process is expanded over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ForEach {
    /// One instance per robot id, with `{robot}` set to the id.
    Robot,
}

/// One `[[process]]` entry as written in the file (placeholders not yet substituted).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessTemplate {
    /// Unique name, `[A-Za-z0-9_-]`; a `for_each` process must include `{robot}`.
    pub name: String,
    #[serde(default)]
    pub for_each: Option<ForEach>,
    /// Executable: absolute, or resolved against the binary directory given at run time.
    pub command: String,
    #[serde(default)]
    pub args: Vec<String>,
    /// Extra environment variables (names must not start with `RESMON_`).
    #[serde(default)]
    pub env: BTreeMap<String, String>,
    #[serde(default = "default_restart")]
    pub restart: RestartPolicy,
    /// Restarts allowed within `restart_window_s`; 0 means the first failure gives up.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    #[serde(default = "default_restart_window_s")]
    pub restart_window_s: f64,
    /// First restart delay; doubles for each restart still inside the window.
    #[serde(default = "default_backoff_initial_s")]
    pub backoff_initial_s: f64,
    #[serde(default = "default_backoff_max_s")]
    pub backoff_max_s: f64,
    /// Overrides `[supervisor] readiness_timeout_s`.
    #[serde(default)]
    pub readiness_timeout_s: Option<f64>,
    /// If set, the process must touch its heartbeat file at least this often once ready.
    #[serde(default)]
    pub liveness_timeout_s: Option<f64>,
    /// If false the process need not signal readiness: it counts as ready once spawned.
    #[serde(default = "default_wait_ready")]
    pub wait_ready: bool,
    /// Whether giving up on this process stops the whole run; defaults to true except for
    /// `for_each` processes.
    #[serde(default)]
    pub critical: Option<bool>,
}

fn default_restart() -> RestartPolicy {
    RestartPolicy::Never
}
fn default_max_restarts() -> u32 {
    3
}
fn default_restart_window_s() -> f64 {
    30.0
}
fn default_backoff_initial_s() -> f64 {
    0.1
}
fn default_backoff_max_s() -> f64 {
    2.0
}
fn default_wait_ready() -> bool {
    true
}

/// A fully expanded process, ready to be handed to the supervisor.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessSpec {
    pub name: String,
    pub command: String,
    pub args: Vec<String>,
    pub env: BTreeMap<String, String>,
    /// The robot id of a `for_each = "robot"` instance.
    pub robot: Option<u32>,
    pub restart: RestartPolicy,
    pub max_restarts: u32,
    pub restart_window: Duration,
    pub backoff_initial: Duration,
    pub backoff_max: Duration,
    pub readiness_timeout: Duration,
    pub wait_ready: bool,
    pub liveness_timeout: Option<Duration>,
    pub critical: bool,
    /// Working directory of the process (the supervisor's when `None`). Not settable from a
    /// launch file: it is for processes the runtime adds itself, such as a host's zenoh link
    /// tunnel, which reads its iceoryx2 config from `./config/iceoryx2.toml`.
    pub cwd: Option<PathBuf>,
    /// Run at this `SCHED_FIFO` priority ([`crate::scheduling`]); normal scheduling when `None`.
    /// Not settable from a launch file: `resmon run --rt-priority` sets it.
    pub rt_priority: Option<u8>,
}

impl ProcessSpec {
    /// A critical, never-restarted process with the launch-file defaults otherwise.
    pub fn new(name: impl Into<String>, command: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            command: command.into(),
            args: Vec::new(),
            env: BTreeMap::new(),
            robot: None,
            restart: default_restart(),
            max_restarts: default_max_restarts(),
            restart_window: Duration::from_secs_f64(default_restart_window_s()),
            backoff_initial: Duration::from_secs_f64(default_backoff_initial_s()),
            backoff_max: Duration::from_secs_f64(default_backoff_max_s()),
            readiness_timeout: Duration::from_secs_f64(default_readiness_timeout_s()),
            wait_ready: default_wait_ready(),
            liveness_timeout: None,
            critical: true,
            cwd: None,
            rt_priority: None,
        }
    }

    /// Delay before a restart when `recent_restarts` restarts already happened inside the
    /// window: `backoff_initial * 2^recent_restarts`, capped at `backoff_max`.
    pub fn backoff_delay(&self, recent_restarts: u32) -> Duration {
        let factor = 2u32.checked_pow(recent_restarts).unwrap_or(u32::MAX);
        self.backoff_initial
            .checked_mul(factor)
            .unwrap_or(Duration::MAX)
            .min(self.backoff_max)
    }
}

/// A parsed and validated launch file.
#[derive(Debug, Clone, PartialEq)]
pub struct LaunchFile {
    pub supervisor: SupervisorSettings,
    /// In start order.
    pub processes: Vec<ProcessTemplate>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLaunchFile {
    #[serde(default)]
    supervisor: SupervisorSettings,
    #[serde(default, rename = "process")]
    processes: Vec<ProcessTemplate>,
}

/// The launch-file (or host-layout) text `text` with `extra` appended to the `args` of every
/// `[[process]]` whose `name` template `select` accepts; the rest of the file is kept as is
/// (comments aside). For runs that change one setting of the embedded launch files, such as a
/// process's `--deadline-ms` or every process's `--spin-us`.
pub fn with_appended_args(text: &str, select: impl Fn(&str) -> bool, extra: &[String]) -> Result<String> {
    let parse_error = |message: String| LaunchError::Parse { origin: "<string>".into(), message };
    let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| parse_error(e.to_string()))?;
    let processes = table.get_mut("process").and_then(toml::Value::as_array_mut).ok_or_else(|| invalid("process", "the launch file defines no [[process]]"))?;
    for (index, process) in processes.iter_mut().enumerate() {
        let field = |name: &str| format!("process[{index}].{name}");
        let name = process.get("name").and_then(toml::Value::as_str).ok_or_else(|| invalid(&field("name"), "missing or not a string"))?;
        if !select(name) {
            continue;
        }
        let args = process
            .as_table_mut()
            .ok_or_else(|| invalid(format!("process[{index}]"), "not a table"))?
            .entry("args")
            .or_insert_with(|| toml::Value::Array(Vec::new()))
            .as_array_mut()
            .ok_or_else(|| invalid(&field("args"), "not an array"))?;
        args.extend(extra.iter().cloned().map(toml::Value::String));
    }
    toml::to_string(&table).map_err(|e| parse_error(e.to_string()))
}

impl LaunchFile {
    /// Parses and validates launch-file text.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        Self::parse(text, "<string>")
    }

    /// Reads, parses and validates a launch file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| LaunchError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    fn parse(text: &str, origin: &str) -> Result<Self> {
        let raw: RawLaunchFile = toml::from_str(text).map_err(|e| LaunchError::Parse {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        let file = Self {
            supervisor: raw.supervisor,
            processes: raw.processes,
        };
        file.validate()?;
        Ok(file)
    }

    /// Checks everything that does not depend on the run-time variables.
    pub fn validate(&self) -> Result<()> {
        self.supervisor.validate()?;
        if self.processes.is_empty() {
            return Err(invalid("process", "the launch file defines no [[process]]"));
        }
        let mut names = BTreeSet::new();
        for (index, template) in self.processes.iter().enumerate() {
            validate_template(index, template)?;
            if !names.insert(template.name.as_str()) {
                return Err(LaunchError::DuplicateName {
                    name: template.name.clone(),
                });
            }
        }
        Ok(())
    }

    /// Expands the templates into processes in start order: file order, `for_each` entries in
    /// the order of `robot_ids`. `vars` supplies every placeholder except `{robot}`.
    pub fn expand(
        &self,
        vars: &BTreeMap<String, String>,
        robot_ids: &[u32],
    ) -> Result<Vec<ProcessSpec>> {
        if vars.contains_key(ROBOT_PLACEHOLDER) {
            return Err(invalid(
                "variables",
                "`robot` is set per instance by for_each and cannot be passed as a variable",
            ));
        }
        let mut seen_ids = BTreeSet::new();
        if let Some(id) = robot_ids.iter().find(|id| !seen_ids.insert(**id)) {
            return Err(invalid(
                "robot ids",
                format!("robot id {id} is listed twice"),
            ));
        }
        let default_readiness = self.supervisor.readiness_timeout()?;
        let mut specs = Vec::new();
        for (index, template) in self.processes.iter().enumerate() {
            match template.for_each {
                None => specs.push(instantiate(index, template, vars, None, default_readiness)?),
                Some(ForEach::Robot) => {
                    for &id in robot_ids {
                        specs.push(instantiate(
                            index,
                            template,
                            vars,
                            Some(id),
                            default_readiness,
                        )?);
                    }
                }
            }
        }
        let mut names = BTreeSet::new();
        for spec in &specs {
            if !names.insert(spec.name.as_str()) {
                return Err(LaunchError::DuplicateName {
                    name: spec.name.clone(),
                });
            }
        }
        Ok(specs)
    }
}

/// Checks a concrete process name: non-empty, only `[A-Za-z0-9_-]` (it becomes a file name).
pub fn validate_process_name(name: &str) -> std::result::Result<(), String> {
    if name.is_empty() {
        return Err("the name is empty".to_string());
    }
    match name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '_' || *c == '-'))
    {
        Some(c) => Err(format!(
            "`{name}` contains `{c}`; names may only use letters, digits, `_` and `-`"
        )),
        None => Ok(()),
    }
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> LaunchError {
    LaunchError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

fn field_path(index: usize, template: &ProcessTemplate, field: &str) -> String {
    format!("process[{index}] ({}).{field}", template.name)
}

#[derive(Clone, Copy)]
enum Bound {
    NonNegative,
    Positive,
}

/// Converts a seconds value, rejecting NaN, infinities, negatives (and zero where it must be
/// positive) with an error naming the field.
fn seconds(field: &str, value: f64, bound: Bound) -> Result<Duration> {
    let ok = value.is_finite()
        && match bound {
            Bound::NonNegative => value >= 0.0,
            Bound::Positive => value > 0.0,
        };
    let requirement = match bound {
        Bound::NonNegative => "a finite number of seconds >= 0",
        Bound::Positive => "a finite number of seconds > 0",
    };
    if !ok {
        return Err(invalid(
            field,
            format!("must be {requirement}, got {value}"),
        ));
    }
    let duration = Duration::try_from_secs_f64(value)
        .map_err(|e| invalid(field, format!("{value} s is not a valid duration: {e}")))?;
    if matches!(bound, Bound::Positive) && duration.is_zero() {
        // Below 1 ns: a deadline that would expire at once.
        return Err(invalid(
            field,
            format!("must be {requirement}, got {value} (shorter than 1 ns)"),
        ));
    }
    Ok(duration)
}

struct ProcessDurations {
    restart_window: Duration,
    backoff_initial: Duration,
    backoff_max: Duration,
    readiness_timeout: Option<Duration>,
    liveness_timeout: Option<Duration>,
}

fn process_durations(index: usize, t: &ProcessTemplate) -> Result<ProcessDurations> {
    let field = |name: &str| field_path(index, t, name);
    let backoff_initial = seconds(
        &field("backoff_initial_s"),
        t.backoff_initial_s,
        Bound::NonNegative,
    )?;
    let backoff_max = seconds(&field("backoff_max_s"), t.backoff_max_s, Bound::NonNegative)?;
    if backoff_max < backoff_initial {
        return Err(invalid(
            field("backoff_max_s"),
            format!(
                "must be >= backoff_initial_s ({}), got {}",
                t.backoff_initial_s, t.backoff_max_s
            ),
        ));
    }
    Ok(ProcessDurations {
        restart_window: seconds(
            &field("restart_window_s"),
            t.restart_window_s,
            Bound::Positive,
        )?,
        backoff_initial,
        backoff_max,
        readiness_timeout: t
            .readiness_timeout_s
            .map(|s| seconds(&field("readiness_timeout_s"), s, Bound::Positive))
            .transpose()?,
        liveness_timeout: t
            .liveness_timeout_s
            .map(|s| seconds(&field("liveness_timeout_s"), s, Bound::Positive))
            .transpose()?,
    })
}

fn validate_template(index: usize, t: &ProcessTemplate) -> Result<()> {
    let field = |name: &str| field_path(index, t, name);

    let name_segments = parse_template(&t.name).map_err(|m| invalid(field("name"), m))?;
    let name_placeholders: BTreeSet<&str> = placeholders(&name_segments).collect();
    if let Some(other) = name_placeholders.iter().find(|p| **p != ROBOT_PLACEHOLDER) {
        return Err(invalid(
            field("name"),
            format!("only `{{robot}}` may be used in a name, found `{{{other}}}`"),
        ));
    }
    let uses_robot = name_placeholders.contains(ROBOT_PLACEHOLDER);
    match (t.for_each, uses_robot) {
        (Some(ForEach::Robot), false) => {
            return Err(invalid(
                field("name"),
                "a for_each = \"robot\" process needs `{robot}` in its name to keep names unique",
            ));
        }
        (None, true) => {
            return Err(invalid(
                field("name"),
                "`{robot}` is only defined in for_each = \"robot\" processes",
            ));
        }
        _ => {}
    }
    let sample = render(&name_segments, |_| Some("1"))
        .map_err(|_| invalid(field("name"), "bad template"))?;
    validate_process_name(&sample).map_err(|m| invalid(field("name"), m))?;

    if t.command.trim().is_empty() {
        return Err(invalid(field("command"), "the command is empty"));
    }
    parse_template(&t.command).map_err(|m| invalid(field("command"), m))?;
    for (i, arg) in t.args.iter().enumerate() {
        parse_template(arg).map_err(|m| invalid(field(&format!("args[{i}]")), m))?;
    }
    for (key, value) in &t.env {
        let env_field = field(&format!("env.{key}"));
        if key.is_empty() || key.contains('=') || key.contains('\0') {
            return Err(invalid(
                env_field,
                "environment variable names must be non-empty and contain no `=` or NUL",
            ));
        }
        if key.starts_with(RESERVED_ENV_PREFIX) {
            return Err(invalid(
                env_field,
                format!(
                    "names starting with `{RESERVED_ENV_PREFIX}` are reserved for the supervisor"
                ),
            ));
        }
        parse_template(value).map_err(|m| invalid(env_field, m))?;
    }
    process_durations(index, t)?;
    Ok(())
}

fn instantiate(
    index: usize,
    t: &ProcessTemplate,
    vars: &BTreeMap<String, String>,
    robot: Option<u32>,
    default_readiness: Duration,
) -> Result<ProcessSpec> {
    let robot_text = robot.map(|id| id.to_string());
    let lookup = |key: &str| -> Option<&str> {
        if key == ROBOT_PLACEHOLDER {
            robot_text.as_deref()
        } else {
            vars.get(key).map(String::as_str)
        }
    };
    let known = || {
        let mut names: Vec<&str> = vars.keys().map(String::as_str).collect();
        if robot.is_some() {
            names.push(ROBOT_PLACEHOLDER);
        }
        names.sort_unstable();
        if names.is_empty() {
            "none".to_string()
        } else {
            names
                .iter()
                .map(|n| format!("{{{n}}}"))
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    let substitute = |field: String, text: &str| -> Result<String> {
        let segments = parse_template(text).map_err(|m| invalid(field.clone(), m))?;
        render(&segments, lookup).map_err(|placeholder| LaunchError::UnknownPlaceholder {
            field,
            placeholder: placeholder.to_string(),
            known: known(),
        })
    };
    let field = |name: &str| field_path(index, t, name);

    let name = substitute(field("name"), &t.name)?;
    validate_process_name(&name).map_err(|m| invalid(field("name"), m))?;
    let command = substitute(field("command"), &t.command)?;
    let args = t
        .args
        .iter()
        .enumerate()
        .map(|(i, arg)| substitute(field(&format!("args[{i}]")), arg))
        .collect::<Result<Vec<_>>>()?;
    let env = t
        .env
        .iter()
        .map(|(k, v)| Ok((k.clone(), substitute(field(&format!("env.{k}")), v)?)))
        .collect::<Result<BTreeMap<_, _>>>()?;
    let durations = process_durations(index, t)?;
    Ok(ProcessSpec {
        name,
        command,
        args,
        env,
        robot,
        restart: t.restart,
        max_restarts: t.max_restarts,
        restart_window: durations.restart_window,
        backoff_initial: durations.backoff_initial,
        backoff_max: durations.backoff_max,
        readiness_timeout: durations.readiness_timeout.unwrap_or(default_readiness),
        wait_ready: t.wait_ready,
        liveness_timeout: durations.liveness_timeout,
        critical: t.critical.unwrap_or(t.for_each.is_none()),
        cwd: None,
        rt_priority: None,
    })
}

#[derive(Debug, PartialEq)]
enum Segment<'a> {
    Literal(&'a str),
    Placeholder(&'a str),
}

fn placeholders<'a>(segments: &'a [Segment<'a>]) -> impl Iterator<Item = &'a str> + 'a {
    segments.iter().filter_map(|s| match s {
        Segment::Placeholder(p) => Some(*p),
        Segment::Literal(_) => None,
    })
}

/// Splits `text` into literals and `{name}` placeholders (`name` is `[A-Za-z0-9_]+`);
/// `{{` and `}}` are literal braces. The error message says what is malformed.
fn parse_template(text: &str) -> std::result::Result<Vec<Segment<'_>>, String> {
    let bytes = text.as_bytes();
    let mut segments = Vec::new();
    let mut literal_start = 0;
    let mut i = 0;
    while i < bytes.len() {
        let doubled = bytes.get(i + 1) == Some(&bytes[i]);
        match bytes[i] {
            b'{' | b'}' if doubled => {
                // Keep one brace of the pair as literal text.
                segments.push(Segment::Literal(&text[literal_start..=i]));
                i += 2;
                literal_start = i;
            }
            b'{' => {
                let rest = &text[i + 1..];
                let end = rest.find('}').ok_or_else(|| {
                    format!("unclosed `{{` in `{text}` (write `{{{{` for a literal brace)")
                })?;
                let name = &rest[..end];
                if name.is_empty() || !name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_')
                {
                    return Err(format!(
                        "invalid placeholder `{{{name}}}` in `{text}`: placeholder names use letters, digits and `_` (write `{{{{` for a literal brace)"
                    ));
                }
                segments.push(Segment::Literal(&text[literal_start..i]));
                segments.push(Segment::Placeholder(name));
                i += end + 2;
                literal_start = i;
            }
            b'}' => {
                return Err(format!(
                    "unmatched `}}` in `{text}` (write `}}}}` for a literal brace)"
                ));
            }
            _ => i += 1,
        }
    }
    segments.push(Segment::Literal(&text[literal_start..]));
    segments.retain(|s| *s != Segment::Literal(""));
    Ok(segments)
}

/// Renders segments; the error is the first placeholder `lookup` has no value for.
fn render<'a, 's>(
    segments: &[Segment<'a>],
    lookup: impl Fn(&str) -> Option<&'s str>,
) -> std::result::Result<String, &'a str> {
    let mut out = String::new();
    for segment in segments {
        match segment {
            Segment::Literal(text) => out.push_str(text),
            Segment::Placeholder(name) => out.push_str(lookup(name).ok_or(*name)?),
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rendered(text: &str, vars: &[(&str, &str)]) -> std::result::Result<String, String> {
        let segments = parse_template(text)?;
        render(&segments, |k| {
            vars.iter().find(|(n, _)| *n == k).map(|(_, v)| *v)
        })
        .map_err(|p| format!("missing {p}"))
    }

    #[test]
    fn appended_args_reach_only_the_selected_processes() {
        let text = "[supervisor]\ngrace_period_s = 1.5\n\n[[process]]\nname = \"world\"\ncommand = \"process_sim\"\nargs = [\"--mode\", \"{mode}\"]\n\n[[process]]\nname = \"agent-{robot}\"\nfor_each = \"robot\"\ncommand = \"robot_agent\"\n";
        let extra = ["--spin-us".to_string(), "0".to_string()];
        let agents_only = LaunchFile::from_toml_str(&with_appended_args(text, |name| name.starts_with("agent"), &extra).unwrap()).unwrap();
        assert_eq!(agents_only.processes[0].args, ["--mode", "{mode}"]);
        assert_eq!(agents_only.processes[1].args, ["--spin-us", "0"], "a process without args gets them");
        assert_eq!(agents_only.supervisor, LaunchFile::from_toml_str(text).unwrap().supervisor);
        let all = LaunchFile::from_toml_str(&with_appended_args(text, |_| true, &extra).unwrap()).unwrap();
        assert_eq!(all.processes[0].args, ["--mode", "{mode}", "--spin-us", "0"]);

        let error = |text: &str| with_appended_args(text, |_| true, &extra).unwrap_err().to_string();
        assert!(error("[supervisor]\n").contains("no [[process]]"), "{}", error("[supervisor]\n"));
        assert!(error("[[process]]\ncommand = \"x\"\n").contains("process[0].name"));
        assert!(error("[[process]]\nname = \"w\"\nargs = \"--x\"\n").contains("process[0].args"));
        assert!(error("[[process]\n").contains("launch file <string>"));
    }

    #[test]
    fn templates_substitute_and_escape_braces() {
        assert_eq!(
            rendered("a-{x}-{y}", &[("x", "1"), ("y", "22")]).unwrap(),
            "a-1-22"
        );
        assert_eq!(rendered("{{x}} {x}", &[("x", "v")]).unwrap(), "{x} v");
        assert_eq!(rendered("plain", &[]).unwrap(), "plain");
        assert_eq!(rendered("{x}", &[]).unwrap_err(), "missing x");
    }

    #[test]
    fn malformed_templates_are_rejected() {
        assert!(parse_template("{open").unwrap_err().contains("unclosed"));
        assert!(parse_template("a}b").unwrap_err().contains("unmatched"));
        assert!(
            parse_template("{}")
                .unwrap_err()
                .contains("invalid placeholder")
        );
        assert!(
            parse_template("${A B}")
                .unwrap_err()
                .contains("invalid placeholder")
        );
    }

    #[test]
    fn backoff_doubles_up_to_the_cap() {
        let mut spec = ProcessSpec::new("p", "/bin/true");
        spec.backoff_initial = Duration::from_millis(100);
        spec.backoff_max = Duration::from_millis(500);
        let delays: Vec<u128> = (0..5).map(|k| spec.backoff_delay(k).as_millis()).collect();
        assert_eq!(delays, vec![100, 200, 400, 500, 500]);
        assert_eq!(spec.backoff_delay(200), Duration::from_millis(500));
    }
}
