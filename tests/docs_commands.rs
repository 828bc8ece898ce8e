//! Every shell command the documentation shows runs. The fenced `sh` and `console` blocks of
//! README.md, CONTRIBUTING.md and docs/*.md are read in order; each command is an `rpgc`
//! command (or `cargo run --release -- …`, which becomes the built `rpgc`), run with `sh` in a
//! temporary folder per document that links the repository's `specs/`, `studies/`,
//! `examples/`, `tests/` and `results/`, so a command may use what an earlier one of the same
//! document wrote. `rpgc train` runs at a tiny budget: its `--updates` divided by 50 (1 to
//! 40), or 2 when it gives none. A `console` block holds `$ COMMAND` lines, each followed by the exact
//! output (stdout, then stderr; a line `...` stands for any number of lines). A command that
//! cannot run here carries a comment `# needs: WHAT` or `# long: WHY`; any other command line
//! fails the test, as does a shell command outside an `sh` or `console` block.
//!
//! The README's own shape is checked too: at most 200 lines, a link to every docs/ page, and
//! the generated results block's two markers in its `## Results` section; and the run counts
//! docs/studies.md gives per study and budget are what planning the study files makes.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The documents whose commands run, README first.
fn documents() -> Vec<PathBuf> {
    let mut docs: Vec<PathBuf> = std::fs::read_dir(root().join("docs"))
        .expect("docs/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "md"))
        .collect();
    docs.sort();
    [root().join("README.md"), root().join("CONTRIBUTING.md")].into_iter().chain(docs).collect()
}

/// A fenced block: its info string, first line number (1-based) and lines.
struct Block {
    info: String,
    line: usize,
    lines: Vec<String>,
}

fn blocks(text: &str) -> Vec<Block> {
    let mut out = Vec::new();
    let mut open: Option<Block> = None;
    for (i, line) in text.lines().enumerate() {
        if let Some(rest) = line.trim_start().strip_prefix("```") {
            match open.take() {
                Some(b) => out.push(b),
                None => {
                    open = Some(Block { info: rest.trim().to_string(), line: i + 2, lines: vec![] })
                }
            }
        } else if let Some(b) = open.as_mut() {
            b.lines.push(line.to_string());
        }
    }
    assert!(open.is_none(), "a fenced block is not closed");
    out
}

/// A command line without its trailing comment, and the comment.
fn split_comment(line: &str) -> (&str, Option<&str>) {
    match line.find(" #") {
        Some(k) => (line[..k].trim(), Some(line[k + 2..].trim())),
        None => (line.trim(), None),
    }
}

/// Whether the comment says why the command does not run here.
fn is_marked(comment: Option<&str>) -> bool {
    comment.is_some_and(|c| c.starts_with("needs:") || c.starts_with("long:"))
}

/// The command as the test runs it, or why it cannot be run.
fn runnable(command: &str) -> Result<String, String> {
    let command = match command.strip_prefix("cargo run --release -- ") {
        Some(rest) => format!("rpgc {rest}"),
        None => command.to_string(),
    };
    if !command.starts_with("rpgc ") {
        return Err(format!(
            "`{command}` is neither an rpgc command nor marked `# needs: …` or `# long: …`"
        ));
    }
    if !command.starts_with("rpgc train ") {
        return Ok(command);
    }
    let mut words: Vec<String> = command.split(' ').map(str::to_string).collect();
    match words.iter().position(|w| w == "--updates") {
        Some(k) => {
            let n: usize = words
                .get(k + 1)
                .and_then(|w| w.parse().ok())
                .ok_or_else(|| format!("`{command}`: --updates without a number"))?;
            words[k + 1] = (n / 50).clamp(1, 40).to_string();
        }
        None => words.extend(["--updates".to_string(), "2".to_string()]),
    }
    Ok(words.join(" "))
}

/// A folder for one document's commands, with the repository's inputs linked in.
fn workspace() -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("temp dir");
    for name in ["specs", "studies", "examples", "tests", "results"] {
        std::os::unix::fs::symlink(root().join(name), dir.path().join(name)).expect("symlink");
    }
    dir
}

/// Runs `command` with `sh` in `dir`; stdout then stderr, and whether it succeeded.
fn run(dir: &Path, command: &str) -> (bool, String) {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_rpgc"));
    let path = format!(
        "{}:{}",
        bin.parent().expect("bin dir").display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let out = Command::new("sh")
        .arg("-c")
        .arg(command)
        .current_dir(dir)
        .env("PATH", path)
        .env("NO_COLOR", "1")
        .output()
        .expect("spawn sh");
    let text =
        format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    (out.status.success(), text)
}

/// Whether `actual` is `expected`, where a line `...` in `expected` stands for any lines.
fn matches(expected: &[&str], actual: &[&str]) -> bool {
    match expected.split_first() {
        None => actual.is_empty(),
        Some((&"...", rest)) => (0..=actual.len()).any(|k| matches(rest, &actual[k..])),
        Some((line, rest)) => {
            actual.first().is_some_and(|a| a.trim_end() == line.trim_end())
                && matches(rest, &actual[1..])
        }
    }
}

/// Logical lines of an `sh` block: continuations joined, blank lines and comments dropped.
fn sh_lines(block: &Block) -> Vec<(usize, String)> {
    let mut out: Vec<(usize, String)> = Vec::new();
    let mut pending: Option<(usize, String)> = None;
    for (k, line) in block.lines.iter().enumerate() {
        let (n, mut text) = pending.take().unwrap_or((block.line + k, String::new()));
        text.push_str(line.trim());
        if let Some(stripped) = text.strip_suffix('\\') {
            pending = Some((n, format!("{} ", stripped.trim_end())));
            continue;
        }
        if !text.is_empty() && !text.starts_with('#') {
            out.push((n, text));
        }
    }
    out
}

fn check_document(doc: &Path, failures: &mut Vec<String>) {
    let text = std::fs::read_to_string(doc).expect("read document");
    let name = doc.strip_prefix(root()).unwrap_or(doc).display().to_string();
    let dir = workspace();
    for block in blocks(&text) {
        match block.info.as_str() {
            "sh" => {
                for (line, command) in sh_lines(&block) {
                    let (command, comment) = split_comment(&command);
                    if is_marked(comment) {
                        continue;
                    }
                    match runnable(command) {
                        Err(why) => failures.push(format!("{name}:{line}: {why}")),
                        Ok(cmd) => {
                            let (ok, output) = run(dir.path(), &cmd);
                            if !ok {
                                failures.push(format!("{name}:{line}: `{cmd}` failed:\n{output}"));
                            }
                        }
                    }
                }
            }
            "console" => {
                let mut k = 0;
                while k < block.lines.len() {
                    let line = block.line + k;
                    let Some(command) = block.lines[k].strip_prefix("$ ") else {
                        failures.push(format!("{name}:{line}: output without a `$ ` command"));
                        break;
                    };
                    let end = (k + 1..block.lines.len())
                        .find(|&j| block.lines[j].starts_with("$ "))
                        .unwrap_or(block.lines.len());
                    let expected: Vec<&str> =
                        block.lines[k + 1..end].iter().map(String::as_str).collect();
                    match runnable(command.trim()) {
                        Err(why) => failures.push(format!("{name}:{line}: {why}")),
                        Ok(cmd) => {
                            let (_, output) = run(dir.path(), &cmd);
                            let actual: Vec<&str> = output.lines().collect();
                            if !matches(&expected, &actual) {
                                failures.push(format!(
                                    "{name}:{line}: `{cmd}` printed\n{output}\ninstead of\n{}",
                                    expected.join("\n")
                                ));
                            }
                        }
                    }
                    k = end;
                }
            }
            _ => {
                for (j, l) in block.lines.iter().enumerate() {
                    let l = l.trim_start();
                    if ["rpgc ", "cargo ", "$ "].iter().any(|p| l.starts_with(p)) {
                        failures.push(format!(
                            "{name}:{}: a shell command outside an `sh` or `console` block",
                            block.line + j
                        ));
                    }
                }
            }
        }
    }
}

#[test]
fn every_documented_command_runs() {
    let mut failures = Vec::new();
    for doc in documents() {
        check_document(&doc, &mut failures);
    }
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

#[test]
fn the_readme_is_a_front_page_that_links_every_docs_page() {
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    let lines = readme.lines().count();
    assert!(lines <= 200, "README.md has {lines} lines, more than 200");
    for doc in documents().iter().skip(2) {
        let page = doc.strip_prefix(root()).expect("in the repository").display().to_string();
        assert!(readme.contains(&format!("]({page})")), "README.md does not link {page}");
    }
    let results = readme.find("\n## Results\n").expect("a `## Results` section");
    let begin = readme
        .find("<!-- results: generated by `rpgc study results results --write README.md`; do not edit -->")
        .expect("the results block's first marker");
    let end = readme.find("<!-- end of generated results -->").expect("its last marker");
    let next = readme[results + 1..].find("\n## ").map_or(readme.len(), |k| results + 1 + k);
    assert!(results < begin && begin < end && end < next, "the markers are not in ## Results");
}

#[test]
fn blocks_comments_and_budgets_are_read_as_documented() {
    let b = blocks("a\n```sh\nrpgc x \\\n  --y 1   # long: z\n# c\n\n```\n");
    assert_eq!((b.len(), b[0].info.as_str(), b[0].line), (1, "sh", 3));
    let lines = sh_lines(&b[0]);
    assert_eq!(lines, vec![(3, "rpgc x --y 1   # long: z".to_string())]);
    assert_eq!(split_comment(&lines[0].1), ("rpgc x --y 1", Some("long: z")));
    assert!(is_marked(Some("long: z")) && !is_marked(Some("prints a table")) && !is_marked(None));
    assert_eq!(
        runnable("cargo run --release -- train a --updates 781").unwrap(),
        "rpgc train a --updates 15"
    );
    assert_eq!(runnable("rpgc train a --updates 3").unwrap(), "rpgc train a --updates 1");
    assert_eq!(runnable("rpgc train a").unwrap(), "rpgc train a --updates 2");
    assert_eq!(runnable("rpgc check a").unwrap(), "rpgc check a");
    assert!(runnable("dot -Tsvg").is_err());
    assert!(matches(&["a", "...", "d"], &["a", "b", "c", "d"]));
    assert!(matches(&["a", "..."], &["a"]));
    assert!(!matches(&["a", "b"], &["a", "c"]));
}

/// docs/studies.md's table of shipped studies gives each one's run count at `smoke`, `small`
/// and `paper`: each is what planning the study file at that budget makes.
#[test]
fn the_studies_table_counts_the_runs_each_budget_plans() {
    let doc = std::fs::read_to_string(root().join("docs/studies.md")).expect("docs/studies.md");
    let mut rows = 0;
    for line in doc.lines() {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let (Some(name), Some(counts)) = (cells.get(1), cells.get(3)) else { continue };
        let Some(name) = name.strip_prefix('`').and_then(|n| n.strip_suffix('`')) else {
            continue;
        };
        let file = root().join("studies").join(format!("{name}.ron"));
        if !file.is_file() {
            continue;
        }
        let documented: Vec<&str> = counts.split(" / ").collect();
        for (budget, n) in ["smoke", "small", "paper"].into_iter().zip(&documented) {
            let tmp = tempfile::tempdir().expect("tempdir");
            let plan = rpgc::study::plan::plan(&file, budget, Some(tmp.path()))
                .unwrap_or_else(|e| panic!("{name} at {budget}: {e}"));
            assert_eq!(n.to_string(), plan.runs.len().to_string(), "{name} at {budget}");
        }
        rows += 1;
    }
    assert!(rows >= 7, "the table lists the shipped studies ({rows} rows read)");
}

/// The subcommands whose `--help` ends with examples, in an order where each example's
/// inputs exist (training writes the runs that evaluation and play read, play the episode
/// that `env replay` reads, `study slurm` the folder `study run-one` trains in).
const HELP_PAGES: [&[&str]; 21] = [
    &["check"],
    &["graph"],
    &["compile"],
    &["rationalize"],
    &["train"],
    &["eval"],
    &["play"],
    &["env", "list"],
    &["env", "show"],
    &["env", "replay"],
    &["study", "run"],
    &["study", "status"],
    &["study", "report"],
    &["study", "publish"],
    &["study", "results"],
    &["study", "slurm"],
    &["study", "run-one"],
    &["study"],
    &["bench", "autodiff"],
    &["bench", "env"],
    &["bench", "train"],
];

/// Every subcommand without subcommands of its own, found from the `Commands:` lists of
/// the help pages down from `page`.
fn leaf_subcommands(page: &[String]) -> Vec<Vec<String>> {
    let out = Command::new(env!("CARGO_BIN_EXE_rpgc"))
        .args(page)
        .arg("--help")
        .output()
        .expect("rpgc --help");
    let help = String::from_utf8_lossy(&out.stdout).into_owned();
    let Some(at) = help.find("Commands:\n") else { return vec![page.to_vec()] };
    // A command's line is indented by two spaces; its wrapped description lines by more.
    let names: Vec<String> = help[at..]
        .lines()
        .skip(1)
        .take_while(|l| !l.trim().is_empty())
        .filter_map(|l| l.strip_prefix("  ").filter(|rest| !rest.starts_with(' ')))
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .filter(|name| name != "help")
        .collect();
    names.iter().flat_map(|n| leaf_subcommands(&[page, std::slice::from_ref(n)].concat())).collect()
}

/// Every subcommand has its examples: the list above is every leaf of the command tree.
#[test]
fn every_subcommand_s_help_has_examples() {
    let leaves = leaf_subcommands(&[]);
    assert!(leaves.len() >= 19, "{leaves:?}");
    for leaf in leaves {
        assert!(
            HELP_PAGES.iter().any(|p| p.iter().copied().eq(leaf.iter().map(String::as_str))),
            "`rpgc {} --help` is not among the pages whose examples run",
            leaf.join(" ")
        );
    }
}

/// The `  rpgc …` lines under a help page's `Examples:` heading.
fn help_examples(help: &str) -> Vec<String> {
    let Some(at) = help.find("Examples:\n") else { return Vec::new() };
    help[at..]
        .lines()
        .skip(1)
        .map_while(|l| l.strip_prefix("  rpgc ").map(|rest| format!("rpgc {}", rest.trim())))
        .collect()
}

/// Every example a `--help` page shows runs, as the documents' commands do (training at a
/// tiny budget), in one folder in the order of [`HELP_PAGES`].
#[test]
fn every_help_example_runs() {
    let dir = workspace();
    let mut failures = Vec::new();
    let mut examples = 0;
    for page in HELP_PAGES {
        let out = Command::new(env!("CARGO_BIN_EXE_rpgc"))
            .args(page.iter().copied().chain(["--help"]))
            .output()
            .expect("rpgc --help");
        let help = String::from_utf8_lossy(&out.stdout).into_owned();
        let here = help_examples(&help);
        if page.len() == 2 || page[0] != "study" {
            assert!(!here.is_empty(), "`rpgc {} --help` shows no examples", page.join(" "));
        }
        for example in here {
            examples += 1;
            match runnable(&example) {
                Err(why) => failures.push(format!("{}: {why}", page.join(" "))),
                Ok(cmd) => {
                    let (ok, output) = run(dir.path(), &cmd);
                    if !ok {
                        failures.push(format!("`{cmd}` failed:\n{output}"));
                    }
                }
            }
        }
    }
    assert!(examples >= 35, "examples run: {examples}");
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

/// The demo notebook is committed executed, every code cell with its outputs and none with
/// an error, and the README's first screen links it.
#[test]
fn the_demo_notebook_is_committed_executed_and_linked_from_the_readme() {
    let page = "examples/notebooks/demo.ipynb";
    let text = std::fs::read_to_string(root().join(page)).expect("the notebook");
    let notebook: serde_json::Value = serde_json::from_str(&text).expect("notebook JSON");
    let cells = notebook["cells"].as_array().expect("cells");
    let code: Vec<&serde_json::Value> = cells.iter().filter(|c| c["cell_type"] == "code").collect();
    assert!(code.len() >= 5, "{} code cells", code.len());
    for (i, cell) in code.iter().enumerate() {
        let outputs = cell["outputs"].as_array().map_or(&[][..], Vec::as_slice);
        assert!(
            !outputs.is_empty() && cell["execution_count"].is_u64(),
            "code cell {i} has no outputs"
        );
        assert!(outputs.iter().all(|o| o["output_type"] != "error"), "code cell {i} failed");
    }
    let readme = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    let first_screen: String = readme.lines().take(40).collect::<Vec<_>>().join("\n");
    assert!(
        first_screen.contains(&format!("]({page})")),
        "README's first screen does not link {page}"
    );
}
