//! Compile: the checked algorithm graph becomes a [`Schedule`], the plain typed plan of one
//! training update that the trainer interprets. This module's types are the interface
//! between the language (spec → graph → compile) and the trainer.
//!
//! [`compile_source`] and [`compile_file`] run the whole front end (parse, expand, graph,
//! checks, compile); [`check_source`] stops at the checked graph.

pub mod builtin;
pub mod mixed;
mod rationalize;
pub mod schedule;
pub mod text;

pub use builtin::{builtin_names, builtin_source, shipped_names};
pub use rationalize::rationalize_source;
pub use schedule::*;
pub use text::schedule_text;

use std::collections::HashMap;
use std::path::Path;

pub use crate::diag::{Code, LangError, Level, Problem, Span};
use crate::graph::check::check;
use crate::graph::{Algorithm, NodeRole, Seating};
use crate::spec::{expand, parse};

/// A spec that passed every check: its graph and the warnings it got.
#[derive(Clone, Debug)]
pub struct Checked {
    /// The algorithm graph.
    pub algorithm: Algorithm,
    /// Warnings (no errors), with the source for rendering; `problems` may be empty.
    pub warnings: LangError,
}

/// Reads a spec file as UTF-8 text (a regular file of at most
/// [`MAX_SOURCE_BYTES`](crate::spec::parse::MAX_SOURCE_BYTES), through [`crate::io`]), with
/// errors as diagnostics.
pub fn read_source(path: &Path) -> Result<String, LangError> {
    let limit = crate::spec::parse::MAX_SOURCE_BYTES as u64;
    crate::io::read_text(path, limit).map_err(|e| {
        let help = match e {
            crate::io::InputError::Open { .. } => "check the path",
            crate::io::InputError::NotRegular { .. } => "pass a `.rpg` spec file",
            crate::io::InputError::TooLarge { .. } => {
                "a spec describes one algorithm graph; is this the right file?"
            }
            crate::io::InputError::NotUtf8 { .. } => "spec files are plain text",
        };
        let problem = Problem::unlocated(Code::Input, e.to_string()).with_help(help);
        LangError::new(&path.display().to_string(), "", vec![problem])
    })
}

/// Parses, expands and checks a spec. Errors (with every warning too) fail it.
pub fn check_source(name: &str, src: &str, sets: &[(String, f64)]) -> Result<Checked, LangError> {
    let (alg, problems) = analyze(src, sets);
    let failed = alg.is_none() || problems.iter().any(Problem::is_error);
    match alg {
        Some(algorithm) if !failed => {
            Ok(Checked { algorithm, warnings: LangError::new(name, src, problems) })
        }
        _ => Err(LangError::new(name, src, problems)),
    }
}

/// [`check_source`] on a file, or on the shipped spec a bare name names ([`spec_source`]).
pub fn check_file(path: &Path, sets: &[(String, f64)]) -> Result<Checked, LangError> {
    let src = spec_source(path)?;
    check_source(&path.display().to_string(), &src, sets)
}

/// The text of spec `path`: the file, or where no such file exists and the path is a bare
/// name (no folder, no extension), the shipped spec of that name (`ad_rpg`), so an installed
/// rpgc reaches the shipped specs from any directory. A bare name that is neither is refused
/// with the nearest shipped name.
pub fn spec_source(path: &Path) -> Result<String, LangError> {
    let bare = path.components().count() == 1 && path.extension().is_none();
    if !bare || path.exists() {
        return read_source(path);
    }
    if let Some(text) = path.to_str().and_then(builtin_source) {
        return Ok(text.to_string());
    }
    read_source(path).map_err(|mut e| {
        let near = path.to_str().and_then(builtin::nearest_shipped);
        let shipped = match near {
            Some(n) => format!("did you mean the shipped spec `{n}`?"),
            None => format!("a bare name trains a shipped spec: {}", shipped_names()),
        };
        for p in &mut e.problems {
            p.help = Some(format!("check the path; {shipped}"));
        }
        e
    })
}

/// Every problem of a spec, errors and warnings, and its graph when it got that far.
pub fn analyze(src: &str, sets: &[(String, f64)]) -> (Option<Algorithm>, Vec<Problem>) {
    let spec = match parse(src) {
        Ok(s) => s,
        Err(problems) => return (None, problems),
    };
    let (expanded, mut problems) = expand(&spec, sets);
    if problems.iter().any(|p| p.code == Code::ExpansionLimit) {
        // The expansion is truncated: checking it would only bury the one real problem.
        return (None, problems);
    }
    let (alg, build_problems) = Algorithm::build(&expanded);
    problems.extend(build_problems);
    problems.extend(check(&alg));
    (Some(alg), merge_loop_repeats(problems))
}

/// One problem per source location: a loop body repeats the same mistake once per
/// iteration, which is reported once with a count.
fn merge_loop_repeats(problems: Vec<Problem>) -> Vec<Problem> {
    let mut out: Vec<(Problem, usize)> = Vec::new();
    let mut seen: HashMap<(Code, Vec<Span>), usize> = HashMap::new();
    for p in problems {
        if p.labels.is_empty() {
            out.push((p, 0));
            continue;
        }
        let key = (p.code, p.labels.iter().map(|l| l.span).collect::<Vec<_>>());
        match seen.get(&key) {
            Some(&i) => out[i].1 += 1,
            None => {
                seen.insert(key, out.len());
                out.push((p, 0));
            }
        }
    }
    out.into_iter()
        .map(|(mut p, n)| {
            if n > 0 {
                p.message = format!(
                    "{} (and {n} more time{} in other loop iterations)",
                    p.message,
                    if n == 1 { "" } else { "s" }
                );
            }
            p
        })
        .collect()
}

/// Checks one `--set NAME=VALUE` param as every front end takes it: `NAME` an identifier
/// (letters, digits, `_`), `VALUE` a finite number. Whether the spec declares `NAME` is the
/// compiler's to say, with the spec's own diagnostics.
///
/// # Errors
/// The reason, as one line.
pub fn check_set(name: &str, value: f64) -> Result<(), String> {
    if name.is_empty() || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return Err(format!("`{name}` is not a param name"));
    }
    if !value.is_finite() {
        return Err(format!("param `{name}`: `{value}` is not a finite number"));
    }
    Ok(())
}

/// Compiles spec text to a schedule. `name` labels diagnostics (usually the file name).
/// Warnings do not make it fail.
pub fn compile_source(
    name: &str,
    src: &str,
    sets: &[(String, f64)],
) -> Result<Schedule, LangError> {
    check_source(name, src, sets).map(|c| schedule(&c.algorithm))
}

/// Compiles a spec file to a schedule.
pub fn compile_file(path: &Path, sets: &[(String, f64)]) -> Result<Schedule, LangError> {
    check_file(path, sets).map(|c| schedule(&c.algorithm))
}

/// One loss term before groups are numbered: its learner, its group's seats (who plays from
/// the switch step on, or the whole episode), who may act before the switch (nobody for a
/// term without one) and kind, and the term's seat, part and weight.
struct RawTerm {
    learner: AgentId,
    seats: [AgentId; 2],
    before: [Vec<AgentId>; 2],
    kind: GroupKind,
    seat: usize,
    part: Option<Part>,
    weight: f64,
}

/// What makes two terms share a rollout group: the group's seats, who acts before its
/// switch step, and its kind.
type GroupKey = ([AgentId; 2], [Vec<AgentId>; 2], GroupKind);

impl RawTerm {
    fn key(&self) -> GroupKey {
        (self.seats, self.before.clone(), self.kind)
    }
}

/// The schedule of a checked graph (the semantics in docs/language.md).
pub fn schedule(alg: &Algorithm) -> Schedule {
    let g = &alg.graph;
    let agents: Vec<Agent> = g
        .node_indices()
        .map(|n| Agent {
            name: g[n].name.clone(),
            role: match &g[n].role {
                NodeRole::Base => Role::Base,
                NodeRole::Fixed => Role::Fixed,
                // A checked graph has every manipulator's target resolved.
                NodeRole::Manipulator { shapes, .. } => {
                    Role::Manipulator { shapes: shapes.map_or(usize::MAX, |s| s.index()) }
                }
            },
        })
        .collect();
    // Terms per learner, with group keys, before groups are numbered.
    let mut raw: Vec<RawTerm> = Vec::new();
    for (_, t) in alg.terms() {
        let kind = match g[t.learner].role {
            NodeRole::Base => GroupKind::Inner,
            NodeRole::Manipulator { .. } => GroupKind::Outer,
            NodeRole::Fixed => continue,
        };
        if t.is_mixed() {
            continue;
        }
        let (learner, o, p) = (t.learner.index(), t.owner.index(), t.partner.index());
        let term = |seats, seat, weight| RawTerm {
            learner,
            seats,
            before: Default::default(),
            kind,
            seat,
            part: None,
            weight,
        };
        match t.seating {
            Seating::Both => {
                raw.push(term([o, p], 0, t.weight / 2.0));
                raw.push(term([p, o], 1, t.weight / 2.0));
            }
            Seating::OwnerIn(0) => raw.push(term([o, p], 0, t.weight)),
            Seating::OwnerIn(_) => raw.push(term([p, o], 1, t.weight)),
        }
    }
    let mixed = mixed::terms(alg);
    // Groups without a switch step first, then those with one; inner before outer in each.
    let mut groups: Vec<RolloutGroup> = Vec::new();
    let mut index: HashMap<GroupKey, GroupId> = HashMap::new();
    for terms in [&raw, &mixed] {
        for kind in [GroupKind::Inner, GroupKind::Outer] {
            for key in terms.iter().filter(|t| t.kind == kind).map(RawTerm::key) {
                if !index.contains_key(&key) {
                    index.insert(key.clone(), groups.len());
                    let (seats, before, kind) = key;
                    groups.push(RolloutGroup { seats, before, kind });
                }
            }
        }
    }
    let mut terms_by_agent: Vec<Vec<LossTerm>> = vec![Vec::new(); agents.len()];
    for t in raw.iter().chain(&mixed) {
        let (seat, weight, part) = (t.seat, t.weight, t.part);
        terms_by_agent[t.learner].push(LossTerm { group: index[&t.key()], seat, weight, part });
    }
    let mut learners = Vec::new();
    let mut bases = Vec::new();
    let mut manipulators = Vec::new();
    for want_base in [true, false] {
        for (id, agent) in agents.iter().enumerate() {
            let is_base = agent.role == Role::Base;
            let is_manip = matches!(agent.role, Role::Manipulator { .. });
            if (want_base && !is_base) || (!want_base && !is_manip) || terms_by_agent[id].is_empty()
            {
                continue;
            }
            if is_base {
                bases.push(id);
            } else {
                manipulators.push(id);
            }
            learners.push(Learner { agent: id, terms: std::mem::take(&mut terms_by_agent[id]) });
        }
    }
    let phases = phases(&agents, &groups, bases, manipulators);
    Schedule {
        algorithm: alg.name.clone(),
        title: alg.title.clone(),
        params: alg.params.clone(),
        agents,
        groups,
        learners,
        phases,
    }
}

/// The phases of one update (Algorithm 1): inner rollouts; with manipulators, the lookahead
/// block of `bases` and `manipulators`; the base step; the critic step of every group.
fn phases(
    agents: &[Agent],
    groups: &[RolloutGroup],
    bases: Vec<AgentId>,
    manipulators: Vec<AgentId>,
) -> Vec<Phase> {
    let inner: Vec<GroupId> =
        (0..groups.len()).filter(|&i| groups[i].kind == GroupKind::Inner).collect();
    let outer: Vec<GroupId> =
        (0..groups.len()).filter(|&i| groups[i].kind == GroupKind::Outer).collect();
    let all: Vec<GroupId> = (0..groups.len()).collect();
    let has_manipulators = agents.iter().any(|a| matches!(a.role, Role::Manipulator { .. }));
    if has_manipulators {
        let manipulator_of =
            |b: AgentId| agents.iter().rposition(|a| a.role == Role::Manipulator { shapes: b });
        let shaped = |m: AgentId| match agents[m].role {
            Role::Manipulator { shapes } => shapes,
            _ => unreachable!("only manipulators are collected as manipulators"),
        };
        let lookahead = LookaheadBlock {
            learners: bases
                .iter()
                .map(|&b| LookaheadLearner { agent: b, manipulator: manipulator_of(b) })
                .collect(),
            inner_groups: inner.clone(),
            outer_groups: outer,
            manipulators: manipulators
                .iter()
                .map(|&m| ShapingStep { agent: m, base: shaped(m) })
                .collect(),
        };
        vec![
            Phase::InnerRollouts { groups: inner.clone() },
            Phase::Lookahead(lookahead),
            Phase::BaseStep { learners: bases, rollout_again: inner },
            Phase::CriticStep { groups: all },
        ]
    } else {
        vec![
            Phase::InnerRollouts { groups: inner },
            Phase::BaseStep { learners: bases, rollout_again: Vec::new() },
            Phase::CriticStep { groups: all },
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const AP_RPG: &str = r#"
algorithm ap_rpg "Adversarial policy, rationality-preserving"
param eps = 0.1
fixed       victim
base        adversary
manipulator adversary_m shapes adversary
adversary   -> (adversary, adversary_m) : 1 - eps
adversary   -> (adversary, victim)      : eps
adversary_m -> (victim, adversary)      : -1
"#;

    #[test]
    fn ap_rpg_schedule_by_hand() {
        let s = compile_source("ap_rpg.rpg", AP_RPG, &[("eps".into(), 0.2)]).expect("compiles");
        assert_eq!(s.params["eps"], 0.2);
        let names: Vec<_> = s.agents.iter().map(|a| a.name.as_str()).collect();
        assert_eq!(names, ["victim", "adversary", "adversary_m"]);
        assert_eq!(s.agents[2].role, Role::Manipulator { shapes: 1 });
        // inner: (adv, adv_m), (adv_m, adv), (adv, victim), (victim, adv); outer: (victim, adv), (adv, victim)
        let seats: Vec<_> = s.groups.iter().map(|g| (g.seats, g.kind)).collect();
        assert_eq!(
            seats,
            [
                ([1, 2], GroupKind::Inner),
                ([2, 1], GroupKind::Inner),
                ([1, 0], GroupKind::Inner),
                ([0, 1], GroupKind::Inner),
                ([0, 1], GroupKind::Outer),
                ([1, 0], GroupKind::Outer),
            ]
        );
        assert_eq!(s.learners.len(), 2);
        let adv = &s.learners[0];
        assert_eq!(adv.agent, 1);
        let w: Vec<_> =
            adv.terms.iter().map(|t| (t.group, t.seat, (t.weight * 1e9).round() / 1e9)).collect();
        assert_eq!(w, [(0, 0, 0.4), (1, 1, 0.4), (2, 0, 0.1), (3, 1, 0.1)]);
        let m = &s.learners[1];
        assert_eq!(m.agent, 2);
        let w: Vec<_> = m.terms.iter().map(|t| (t.group, t.seat, t.weight)).collect();
        assert_eq!(w, [(4, 0, -0.5), (5, 1, -0.5)]);
        let inner = vec![0, 1, 2, 3];
        assert_eq!(
            s.phases,
            [
                Phase::InnerRollouts { groups: inner.clone() },
                Phase::Lookahead(LookaheadBlock {
                    learners: vec![LookaheadLearner { agent: 1, manipulator: Some(2) }],
                    inner_groups: inner.clone(),
                    outer_groups: vec![4, 5],
                    manipulators: vec![ShapingStep { agent: 2, base: 1 }],
                }),
                Phase::BaseStep { learners: vec![1], rollout_again: inner },
                Phase::CriticStep { groups: vec![0, 1, 2, 3, 4, 5] },
            ]
        );
        assert_eq!(s.validate(), Ok(()));
    }

    #[test]
    fn validate_refuses_what_the_trainer_cannot_run() {
        let s = compile_source("ap_rpg.rpg", AP_RPG, &[]).expect("compiles");
        let mut bad = s.clone();
        let Phase::Lookahead(block) = &mut bad.phases[1] else { panic!("a lookahead block") };
        block.learners.clear();
        assert_eq!(
            bad.validate().unwrap_err().to_string(),
            "the base of manipulator `adversary_m` takes no lookahead step"
        );
        let mut bad = s.clone();
        bad.learners[1].terms.retain(|t| t.group != 4 && t.group != 5);
        bad.learners[1].terms.push(LossTerm { group: 2, seat: 0, weight: 1.0, part: None });
        bad.groups[2].seats = [0, 0];
        assert!(matches!(bad.validate(), Err(ScheduleError::BaseDoesNotPlay { .. })));
        let mut bad = s;
        bad.phases[2] = Phase::BaseStep { learners: vec![0], rollout_again: vec![] };
        assert_eq!(bad.validate().unwrap_err().to_string(), "`victim` is stepped but has no terms");
    }

    #[test]
    fn pins_self_play_and_plain_actor_critic() {
        let src = "algorithm x\nbase a\nbase v\nv -> (v@0, a) : 1\na -> (a, v@0) : 2\na -> (a, a) : 1\nv -> (v, a@0) : 1";
        let s = compile_source("x", src, &[]).expect("compiles");
        let seats: Vec<_> = s.groups.iter().map(|g| g.seats).collect();
        assert_eq!(seats, [[1, 0], [0, 0], [0, 1]]);
        let v = s.learner(1).expect("v learns");
        assert_eq!(
            v.terms,
            [
                LossTerm { group: 0, seat: 0, weight: 1.0, part: None },
                LossTerm { group: 2, seat: 1, weight: 1.0, part: None }
            ]
        );
        let a = s.learner(0).expect("a learns");
        assert_eq!(
            a.terms,
            [
                LossTerm { group: 0, seat: 1, weight: 2.0, part: None },
                LossTerm { group: 1, seat: 0, weight: 0.5, part: None },
                LossTerm { group: 1, seat: 1, weight: 0.5, part: None }
            ]
        );
        assert_eq!(s.phases.len(), 3);
        assert!(!s.has_manipulators());
        assert!(!s.is_self_play());
    }

    #[test]
    fn self_play_is_told_from_every_other_shipped_spec() {
        for name in crate::compile::builtin_names().split(", ") {
            let s =
                compile_source(name, crate::compile::builtin_source(name).unwrap(), &[]).unwrap();
            assert_eq!(s.is_self_play(), name == "sp", "{name}");
        }
    }

    #[test]
    fn lang_error_renders_every_problem_with_source() {
        let src = "algorithm x\nbase a\nbase a\na -> (a, zz) : 1\n";
        let err = compile_source("two.rpg", src, &[]).expect_err("two errors");
        let handler =
            miette::GraphicalReportHandler::new_themed(miette::GraphicalTheme::unicode_nocolor())
                .with_width(80);
        let mut out = String::new();
        handler.render_report(&mut out, &err).expect("renders");
        assert!(out.contains("two.rpg: 2 errors, 0 warnings"), "{out}");
        assert!(
            out.contains("agent `a` is declared twice") && out.contains("no agent is called `zz`"),
            "{out}"
        );
        assert!(out.contains("a -> (a, zz) : 1"), "source excerpt missing: {out}");
        let report = miette::Report::new(err);
        assert!(format!("{report:?}").contains("no agent is called `zz`"));
    }

    #[test]
    fn loop_repeats_are_merged_and_out_of_range_indices_explained() {
        let src =
            "algorithm x\nparam n = 3\nfor i in 0..n { base b[i] b[i] -> (b[i], b[i + 1]) : 1 }\n";
        let err = compile_source("x", src, &[]).expect_err("b[3] is unknown");
        assert_eq!(err.problems.len(), 1, "{:?}", err.problems);
        let p = &err.problems[0];
        assert_eq!(p.code, Code::UnknownAgent);
        assert_eq!(p.message, "no agent is called `b[3]`");
        assert!(
            p.help.as_deref().is_some_and(|h| h.contains("`b[0]`, `b[1]`, `b[2]`")),
            "{:?}",
            p.help
        );
        let src =
            "algorithm x\nparam n = 3\nfor i in 0..n { base b[i] b[i] -> (c[i], b[i]) : 1 }\n";
        let err = compile_source("x", src, &[]).expect_err("c is unknown");
        assert_eq!(err.problems.len(), 1);
        assert_eq!(
            err.problems[0].message,
            "no agent is called `c[0]` (and 2 more times in other loop iterations)"
        );
    }

    #[test]
    fn errors_fail_and_warnings_do_not() {
        let err = compile_source("bad.rpg", "algorithm x\nbase a\na -> (a, b) : 1", &[])
            .expect_err("unknown agent");
        assert_eq!(err.problems[0].code, Code::UnknownAgent);
        let ok = check_source("warn.rpg", "algorithm x\nbase a\nbase b\na -> (a, a) : 1", &[])
            .expect("warning only");
        assert_eq!(ok.warnings.problems[0].code, Code::Untrained);
    }

    /// A series key reads back from its label, for every series of every shipped spec, and
    /// the label's parts are the ones the language names (hand-written labels below).
    #[test]
    fn series_keys_read_back_from_their_labels() {
        let mut checked = 0;
        for (name, src) in builtin::BUILTIN_SPECS.iter().chain(builtin::COMEDI_SPECS) {
            let schedule = compile_source(name, src, &[]).unwrap();
            for key in schedule.series_keys() {
                assert_eq!(key.to_string().parse::<SeriesKey>(), Ok(key.clone()), "{name}");
                checked += 1;
            }
        }
        assert!(checked > 20, "series checked: {checked}");
        let mixed: SeriesKey = "{c,x}~>c|c (mixed outer) (before)".parse().unwrap();
        assert_eq!(mixed.seats, ["{c,x}~>c".to_string(), "c".to_string()]);
        assert_eq!((mixed.kind, mixed.part), (SeriesKind::MixedOuter, Some(Part::Before)));
        let whole: SeriesKey = "p|p (outer)".parse().unwrap();
        assert_eq!((whole.kind, whole.part), (SeriesKind::Outer, None));
        assert_eq!(whole.with_part(Part::After).to_string(), "p|p (outer) (after)");
        let near = "p|p (innr)".parse::<SeriesKey>().unwrap_err();
        assert_eq!(near.near.as_deref(), Some("p|p (inner)"));
        for bad in ["p|p", "p (inner)", "|p (inner)", "p| (outer)", "p|q|r (inner)", ""] {
            assert!(bad.parse::<SeriesKey>().is_err(), "{bad:?} read as a series");
        }
    }

    /// Maps keyed by series list them in their labels' order, the order metrics and
    /// summaries have always been written in.
    #[test]
    fn series_keys_order_as_their_labels() {
        let labels = ["q|p (inner)", "p|p (outer)", "p|q (inner)", "{a,b}~>p|p (mixed)"];
        let keys: std::collections::BTreeSet<SeriesKey> =
            labels.iter().map(|l| l.parse().unwrap()).collect();
        let mut sorted = labels.to_vec();
        sorted.sort_unstable();
        assert_eq!(keys.iter().map(ToString::to_string).collect::<Vec<_>>(), sorted);
    }
}
