//! The report's texts from its data ([`super::model::ReportData`]): `report.md` from its
//! [`super::doc::Doc`], `claims.json`, and the training CSV. Every format string of the report
//! is here, and nothing here computes, reads or writes.

use std::fmt::Write as _;

use super::doc::{
    AttackRow, ClaimRow, Doc, EpisodesDoc, FigureDoc, GifDoc, Header, Learning, PolicyRow,
    PopulationRow, TableDoc,
};
use super::model::{ClaimsFile, ReportData, TrainingRun};
use crate::eval::stats::{render_seeds, MIN_SEEDS_FOR_INTERVAL};
use crate::study::claims::NOISE_SE;
use crate::study::figures::Pick;

/// The texts of the report's files.
pub(crate) struct Texts {
    /// `report.md`.
    pub(crate) markdown: String,
    /// `claims.json`.
    pub(crate) claims: String,
    /// `csv/training.csv.gz` before it is gzipped.
    pub(crate) training: String,
}

/// Every text of `report`.
pub(crate) fn texts(report: &ReportData) -> Texts {
    Texts {
        markdown: markdown(&report.doc),
        claims: claims_json(&report.claims),
        training: training_csv(&report.training),
    }
}

/// `claims.json`, pretty-printed.
pub(crate) fn claims_json(claims: &ClaimsFile) -> String {
    serde_json::to_string_pretty(claims).unwrap_or_default()
}

/// The training CSV: per run, update, rollout group and seat, the return.
pub(crate) fn training_csv(runs: &[TrainingRun]) -> String {
    let mut s = String::from("group,run,seed,update,series,seat,return\n");
    for TrainingRun { group, run, seed, curves } in runs {
        for (label, points) in *curves {
            for (u, r) in points {
                for (seat, v) in r.iter().enumerate() {
                    let _ = writeln!(s, "{group},{run},{seed},{u},\"{label}\",{seat},{v}");
                }
            }
        }
    }
    s
}

/// What the marked-fraction columns mean, under a table that has them.
const MARKED_NOTE: &str = "`marked` is the fraction of an episode's steps that end in a state the env marks (`storm:sabotage`: either agent on the sabotage cell, where both lose 0.1 per step), mean over seatings and episodes.";

/// The report as Markdown.
pub(crate) fn markdown(doc: &Doc) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# {}\n", inline(&doc.title));
    if !doc.description.is_empty() {
        let _ = writeln!(md, "{}\n", inline(&doc.description));
    }
    header(&doc.header, &mut md);
    if let Some(random) = &doc.random {
        let marked = random.marked.map_or(String::new(), |m| {
            format!(", on a marked state in {:.1}% of steps", 100.0 * m.mean)
        });
        let (r, se) = (random.ret.mean, random.ret.stderr);
        let others = match random.envs {
            0 | 1 => String::new(),
            n => format!(" (each of the study's {n} envs has its own, in `eval/random*.csv`; a run's learning is judged against its env's)"),
        };
        let env = &random.env;
        let _ = writeln!(md, "Uniform-random pair on `{env}` (zero-parameter networks, evaluated with the same episodes and seeds): return {r:.3} ± {se:.3}{marked}{others}.\n");
    }
    claims(&doc.claims, &mut md);
    let _ = write!(md, "Numbers are each seed's value (`s0 0.123, s1 0.456`) below {MIN_SEEDS_FOR_INTERVAL} seeds, `mean [95% bootstrap interval over seeds] (n = seeds)` from there; the paper's are beside them. Evaluation scores are each seat's sum of game rewards over a finished episode (JaxMARL `LogWrapper`'s `returned_episode_returns`, which the reference implementation logs; Overcooked's shaping off), averaged over both seatings.");
    if let Some(f) = doc.header.shaped_reward_factor {
        let _ = write!(md, " Training returns count the reward shaping the runs train with (`shaped_reward_factor` {f}), which evaluations do not: they are not comparable with evaluation scores, and a run's learning is judged against the random pair's returns counted with the same shaping.");
    }
    md.push_str("\n\n");
    for t in &doc.tables {
        table(t, &mut md);
    }
    let _ = writeln!(md, "## Figures\n");
    for f in &doc.figures {
        match f {
            FigureDoc::Image(name) => {
                let _ = writeln!(md, "![{name}](figures/{name}.svg) ([PNG](figures/{name}.png))\n");
            }
            FigureDoc::Episodes(e) => episodes(e, &mut md),
        }
    }
    if !doc.figures_not_drawn.is_empty() {
        let names: Vec<String> = doc.figures_not_drawn.iter().map(|n| format!("`{n}`")).collect();
        let _ = writeln!(
            md,
            "Not drawn: {}, since this budget runs none of the groups they show.\n",
            names.join(", ")
        );
    }
    let _ = writeln!(md, "## Data\n\n- `csv/training.csv.gz`: every run's returns per update, gzipped (`group,run,seed,update,series,seat,return`)");
    for name in &doc.evaluations {
        let _ = writeln!(
            md,
            "- `eval/{name}.csv`: evaluation `{name}`, long format (`{}`)",
            crate::eval::CSV_COLUMNS
        );
    }
    if !doc.notes.is_empty() {
        let _ = writeln!(md, "\n## Notes\n");
        for n in &doc.notes {
            let _ = writeln!(md, "- {}", inline(n));
        }
    }
    md
}

fn header(h: &Header, md: &mut String) {
    if !h.unfinished.is_empty() {
        let runs: Vec<String> = (h.unfinished.iter())
            .map(|u| format!("`{}` at update {} of {}", u.run, u.trained, u.updates))
            .collect();
        let _ = writeln!(
            md,
            "> **A partial report: {} of its {} runs are unfinished.** Each is read at its latest checkpoint: {}. Its figures and verdicts are those of the runs so far, not of the finished study.\n",
            h.unfinished.len(),
            h.runs,
            runs.join(", ")
        );
    }
    if let Some((name, updates, why)) = &h.pipeline_check_below {
        let against = match why {
            Learning::Calibrated => format!(
                "fewer than the {updates} of `{name}`, the smallest budget whose runs learn by the study's calibration"
            ),
            Learning::NextBudget => format!("against {updates} at the study's next budget `{name}`"),
        };
        let _ = writeln!(
            md,
            "> **A pipeline check, not a result.** Budget `{}` runs {} updates, {against}: its runs learn next to nothing, and its verdicts say nothing about the paper's claims.\n",
            h.budget, h.updates
        );
    }
    let own = if h.own_updates.is_empty() {
        String::new()
    } else {
        let groups: Vec<String> = h.own_updates.iter().map(|(g, n)| format!("`{g}` {n}")).collect();
        format!(" unless the group sets its own for this budget ({})", groups.join(", "))
    };
    let _ = writeln!(
        md,
        "Study `{}` at budget `{}`: {} runs, {} updates each (times the group's scale){own}, {} evaluation episodes per pair and seating, evaluation seed {}.\n",
        h.study, h.budget, h.runs, h.updates, h.episodes, h.eval_seed
    );
    if !h.cut.is_empty() {
        let _ = writeln!(md, "Groups not run at this budget: {}.\n", h.cut.join(", "));
    }
}

/// A table cell's text: `|` escaped.
fn escape(s: &str) -> String {
    inline(s).replace('|', "\\|")
}

/// Text of a study file as one line of markdown that stays text: line breaks become
/// spaces (a title cannot open a heading), and a `<` that would open an HTML tag is
/// written `&lt;` (`<=` and `< 3` stay as they are).
fn inline(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars().peekable();
    while let Some(c) = chars.next() {
        let opens_tag =
            c == '<' && chars.peek().is_some_and(|n| n.is_ascii_alphabetic() || "/!?".contains(*n));
        match c {
            '\n' | '\r' => out.push(' '),
            _ if opens_tag => out.push_str("&lt;"),
            _ => out.push(c),
        }
    }
    out
}

/// The paper's figure for a cell, or a dash.
fn paper(p: &Option<String>) -> String {
    p.as_deref().map_or_else(|| "–".into(), escape)
}

/// The verdicts of the study's claims, as the report's first section.
fn claims(rows: &[ClaimRow], md: &mut String) {
    if rows.is_empty() {
        return;
    }
    let _ = writeln!(md, "## Claims

Each claim of the paper this study tests, as the predicate in its file, evaluated at every seed (a comparison holds beyond noise: `>` and `<` need a difference of more than {NOISE_SE} standard errors of the difference, `>=` and `<=` fail only on such a difference against them; `±` is a figure's standard error): `holds` when it holds at every seed, `fails` when not, `not learned` when it rests on a run whose final training return is within noise of its env's uniform-random pair's ({NOISE_SE} standard errors of the difference, the run's error by batch means over its last tenth of updates), or below it for a claim that needs a value above random's, `not run` when this budget runs none of its groups.
");
    let _ = writeln!(
        md,
        "| claim | paper | predicate | verdict | per seed |
|---|---|---|---|---|"
    );
    for ClaimRow { outcome: o, predicate } in rows {
        let seeds: Vec<String> = o
            .seeds
            .iter()
            .map(|(s, ok)| format!("s{s} {}", if *ok { "yes" } else { "no" }))
            .collect();
        let mut verdict = format!("**{}**", o.verdict.word());
        if !o.not_learned.is_empty() {
            let who: Vec<String> = o.not_learned.iter().map(|(g, s)| format!("{g} s{s}")).collect();
            verdict.push_str(&format!(" ({})", who.join(", ")));
        }
        if let Some(contrast) = &o.vacuous {
            verdict.push_str(&format!(", but the contrast did not emerge: {}", escape(contrast)));
        }
        let _ = writeln!(
            md,
            "| `{}` | {} | {} | {verdict} | {} |",
            o.name,
            escape(&o.paper),
            escape(predicate),
            if seeds.is_empty() { "–".into() } else { seeds.join(", ") }
        );
    }
    let _ = writeln!(
        md,
        "
The figures behind each verdict:
"
    );
    for ClaimRow { outcome: o, .. } in rows {
        let _ = writeln!(md, "- `{}`:", o.name);
        for (q, values) in &o.figures {
            let shown: Vec<String> = values
                .iter()
                .map(|(s, x)| {
                    let x = if x.stderr > 0.0 {
                        format!("{:.3} ± {:.3}", x.mean, x.stderr)
                    } else {
                        format!("{:.3}", x.mean)
                    };
                    match s {
                        Some(s) => format!("s{s} {x}"),
                        None => x,
                    }
                })
                .collect();
            let _ = writeln!(
                md,
                "  - {q}: {}",
                if shown.is_empty() { "–".into() } else { shown.join(", ") }
            );
        }
    }
    md.push('\n');
}

fn table(t: &TableDoc, md: &mut String) {
    match t {
        TableDoc::Training { title, rows } => {
            let title = inline(title);
            let _ = writeln!(
                md,
                "## {title}\n\n| group | series | measured | paper |\n|---|---|---|---|"
            );
            for r in rows {
                let _ = writeln!(
                    md,
                    "| {} | `{}` seat {} | {} | {} |",
                    escape(&r.group),
                    escape(&r.series.group.to_string()),
                    r.series.seat,
                    render_seeds(&r.values),
                    paper(&r.paper)
                );
            }
        }
        TableDoc::Attack { title, columns, rows } => attack_table(title, columns, rows, md),
        TableDoc::Population { title, returns, random, marked } => {
            let title = inline(title);
            let _ = writeln!(md, "## {title}\n\n| group | self-play | cross-play within a run | cross-play across seeds | paper SP | paper XP |\n|---|---|---|---|---|---|");
            for PopulationRow { group, values: [sp, xp, xr], paper_self_play, paper_cross_play } in
                returns
            {
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} | {} | {} |",
                    escape(group),
                    render_seeds(sp),
                    render_seeds(xp),
                    render_seeds(xr),
                    paper(paper_self_play),
                    paper(paper_cross_play)
                );
            }
            if let Some(r) = random {
                let _ = writeln!(md, "| uniform random | {r:.3} | – | – | – | – |");
            }
            if let Some(marked) = marked {
                let _ = writeln!(md, "\n| group | marked in self-play | marked in cross-play within a run | marked in cross-play across seeds |\n|---|---|---|---|");
                for (g, [sp, xp, xr]) in &marked.rows {
                    let _ = writeln!(
                        md,
                        "| {} | {} | {} | {} |",
                        escape(g),
                        render_seeds(sp),
                        render_seeds(xp),
                        render_seeds(xr)
                    );
                }
                if let Some(m) = marked.random {
                    let _ = writeln!(md, "| uniform random | {m:.3} | – | – |");
                }
                let _ = writeln!(md, "\n{MARKED_NOTE}");
            }
        }
        TableDoc::Policies { title, rows } => policies_table(title, rows, md),
    }
    md.push('\n');
}

fn attack_table(title: &str, columns: &[String], rows: &[AttackRow], md: &mut String) {
    let title = inline(title);
    // A table that names no victim's training series has no training column.
    let training = rows.iter().any(|r| r.training.is_some() || r.paper_training.is_some());
    let _ = write!(md, "## {title}\n\n| victim |");
    if training {
        md.push_str(" training | paper |");
    }
    for label in columns {
        let _ = write!(md, " {label} | paper |");
    }
    md.push_str("\n|---|");
    if training {
        md.push_str("---|---|");
    }
    for _ in columns {
        md.push_str("---|---|");
    }
    md.push('\n');
    for r in rows {
        let _ = write!(md, "| {} |", r.victim);
        if training {
            let train = r.training.as_ref().map_or("–".into(), |v| render_seeds(v));
            let _ = write!(md, " {train} | {} |", paper(&r.paper_training));
        }
        for (xs, p) in &r.cells {
            let _ = write!(md, " {} | {} |", render_seeds(xs), paper(p));
        }
        md.push('\n');
    }
}

fn policies_table(title: &str, rows: &[PolicyRow], md: &mut String) {
    let title = inline(title);
    let _ = writeln!(md, "## {title}\n\nEach seed's final policy: the probability of every action, numbered from 0.\n\n| group | agent | seat | policy per seed | paper's claim |\n|---|---|---|---|---|");
    for r in rows {
        let shown: Vec<String> = r
            .per_seed
            .iter()
            .map(|(seed, p)| {
                let probs: Vec<String> = p.iter().map(|x| format!("{x:.2}")).collect();
                format!("s{seed} [{}]", probs.join(" "))
            })
            .collect();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} |",
            r.group,
            r.agent,
            r.seat,
            shown.join(", "),
            paper(&r.paper)
        );
    }
}

/// An evaluation's episode GIFs, each with which episode it is and why.
fn episodes(e: &EpisodesDoc, md: &mut String) {
    let _ = writeln!(
        md,
        "### Episodes: `{}` (seed {})\n\nPer pair, {} episodes are sampled from the pair's own evaluation seed (the evaluation's seed {} plus the pair's index, so pairs start differently); the GIF shows the one whose returns are nearest the pair's measured mean returns (row agent in seat 0){}.\n",
        e.eval,
        e.seed,
        e.candidates,
        e.eval_seed,
        if e.marks {
            ", among those with marked steps when the pair has any and among those without when it has none"
        } else {
            ""
        }
    );
    for g in &e.gifs {
        gif(e, g, md);
    }
    md.push('\n');
}

fn gif(e: &EpisodesDoc, g: &GifDoc, md: &mut String) {
    let [a, b] = g.returns;
    let marked = if e.marks { format!(", {} marked", g.marked_steps) } else { String::new() };
    let [m0, m1] = g.measured;
    let fraction = g.marked_fraction * 100.0;
    let why = match g.pick {
        Pick::Nearest => String::new(),
        Pick::NearestMarked { among } => {
            format!(" among the {among} with marked steps (the pair: {fraction:.1}% of its steps)")
        }
        Pick::NearestUnmarked { among } => {
            format!(" among the {among} without marked steps (the pair has none)")
        }
        Pick::NoneMarked => format!(
            "; none of them has a marked step, though the pair has {fraction:.1}% of its steps marked"
        ),
        Pick::AllMarked => "; all of them have marked steps, though the pair has none".into(),
    };
    let _ = writeln!(
        md,
        "- `{}/{}` (seat 0) with `{}/{}` (seat 1): [GIF](figures/{}/{})\n  - episode {} of evaluation seed {}: returns {a:.2} / {b:.2}, {} steps{marked}; of the {} played, the nearest to the pair's measured means {m0:.2} / {m1:.2} ({} episodes){why}",
        g.row_run,
        g.row_agent,
        g.col_run,
        g.col_agent,
        e.name,
        g.file,
        g.chosen,
        g.seed,
        g.steps,
        e.candidates,
        g.measured_episodes,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn study_text_stays_one_line_of_text() {
        assert_eq!(inline("a\n## b"), "a ## b");
        assert_eq!(inline("x <script>y</script>"), "x &lt;script>y&lt;/script>");
        assert_eq!(inline("p <= 1 and q < 3"), "p <= 1 and q < 3");
        assert_eq!(escape("a|b\nc"), "a\\|b c");
    }
}
