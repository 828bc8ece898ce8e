//! `rpgc play` end to end: trained runs are played, the episode files replay through
//! `rpgc env replay` to the same rewards, the GIF decodes to one frame per state with the
//! known reset drawn, the HTML viewer works in a real headless Chromium (slider moved by the
//! address's `#step=N`, shown step and screenshot pixels checked), and a person plays in the
//! human seat under tmux. Chromium and tmux come from `.ci/install-browser.sh`; the tests that
//! need them say so and skip when they are absent.

mod common;
use common::{ok, rpgc};

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

use rpgc::view::canvas::{colour, PALETTE};
use rpgc::view::StepsFile;

/// A one-update SP run on `env` in `dir/run`: a real checkpoint, small networks.
fn train(dir: &Path, env: &str) -> PathBuf {
    let config = dir.join("tiny.ron");
    std::fs::write(&config, "(num_envs: 2, hidden: [8], updates: 1)").unwrap();
    let run = dir.join("run");
    let spec = concat!(env!("CARGO_MANIFEST_DIR"), "/specs/sp.rpg");
    let args = ["train", spec, "--env", env, "--config", config.to_str().unwrap()];
    ok(&rpgc(&[&args[..], &["--out", run.to_str().unwrap(), "--quiet"]].concat()));
    run
}

fn steps_file(path: &Path) -> StepsFile {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn played_episodes_replay_to_the_same_rewards_with_probabilities_of_both_agents() {
    for env in ["storm", "overcooked:cramped_room", "hanabi:3x3"] {
        let tmp = tempfile::tempdir().unwrap();
        let run = train(tmp.path(), env);
        let out = tmp.path().join("episodes");
        let run_s = run.to_str().unwrap();
        let printed = ok(&rpgc(&[
            "play",
            run_s,
            &format!("{run_s}:p"),
            "--episodes",
            "2",
            "--seed",
            "5",
            "--out",
            out.to_str().unwrap(),
        ]));
        assert!(printed.contains("episode 1:"), "{printed}");
        for k in 0..2 {
            let steps = steps_file(&out.join(format!("episode-{k}.steps.json")));
            assert_eq!(steps.env, env);
            let replay = out.join(format!("episode-{k}.json"));
            let lines = ok(&rpgc(&["env", "replay", replay.to_str().unwrap()]));
            let records: Vec<serde_json::Value> =
                lines.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
            assert_eq!(records.len(), steps.steps.len() + 1, "{env}");
            let mut total = [0.0f32; 2];
            for (rec, step) in records[1..].iter().zip(&steps.steps) {
                let reward: [f32; 2] = serde_json::from_value(rec["reward"].clone()).unwrap();
                assert_eq!(reward, step.reward, "{env} episode {k} step {}", step.t);
                total = [total[0] + reward[0], total[1] + reward[1]];
                // The probabilities were of the state before the step: zero where it was
                // illegal, summing to one, and the action played had some.
                let before = &records[step.t - 1];
                let legal: [Vec<bool>; 2] =
                    serde_json::from_value(before["legal"].clone()).unwrap();
                for (seat, probs) in step.probs.iter().enumerate() {
                    let probs = probs.as_ref().expect("policies give probabilities");
                    let sum: f32 = probs.iter().sum();
                    assert!((sum - 1.0).abs() < 1e-4, "{env}: probabilities sum to {sum}");
                    assert!(probs.iter().zip(&legal[seat]).all(|(&p, &l)| l || p == 0.0));
                    assert!(probs[step.actions[seat]] > 0.0);
                }
            }
            assert_eq!(total, steps.returns);
            assert_eq!(records.last().unwrap()["done"], serde_json::json!(true));
        }
        // The same seed plays the same episodes.
        let again = tmp.path().join("again");
        ok(&rpgc(&[
            "play",
            run_s,
            "--episodes",
            "1",
            "--seed",
            "5",
            "--out",
            again.to_str().unwrap(),
        ]));
        assert_eq!(
            std::fs::read(out.join("episode-0.json")).unwrap(),
            std::fs::read(again.join("episode-0.json")).unwrap()
        );
    }
}

#[test]
fn bad_play_arguments_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let out = rpgc(&["play", tmp.path().to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("latest.safetensors"));
    let out = rpgc(&["play", "x", "--seats", "0"]);
    assert_eq!(out.status.code(), Some(2));
    let out = rpgc(&["play", "x", "--human", "2"]);
    assert_eq!(out.status.code(), Some(2));
}

/// Without `--out` the episodes go under `runs/`, a second `play` into a fresh folder; an
/// `--out` holding an episode file of the same name is refused and left as it was.
#[test]
fn played_episodes_go_under_runs_and_never_overwrite_one() {
    let tmp = tempfile::tempdir().unwrap();
    let run = train(tmp.path(), "storm");
    let run_s = run.to_str().unwrap();
    let play = |extra: &[&str]| {
        common::rpgc_in(tmp.path(), &[&["play", run_s, "--seed"][..], extra].concat())
    };
    ok(&play(&["1"]));
    let first = tmp.path().join("runs/episodes/episode-0.json");
    let before = std::fs::read(&first).expect("runs/episodes/episode-0.json");
    ok(&play(&["2"]));
    assert_eq!(std::fs::read(&first).unwrap(), before);
    let folders = std::fs::read_dir(tmp.path().join("runs")).unwrap().count();
    assert_eq!(folders, 2, "a second folder under runs/");
    let out = tmp.path().join("runs/episodes");
    let refused = play(&["3", "--out", out.to_str().unwrap()]);
    assert_eq!(refused.status.code(), Some(1), "{}", common::text(&refused));
    assert!(common::text(&refused).contains("episode-0.json"), "{}", common::text(&refused));
    assert_eq!(std::fs::read(&first).unwrap(), before);
    assert!(!tmp.path().join("episodes").exists());
}

/// Frames of a GIF composed onto one canvas of palette indices, as a viewer shows them.
fn gif_frames(path: &Path) -> (usize, usize, Vec<Vec<u8>>) {
    let mut options = gif::DecodeOptions::new();
    options.set_color_output(gif::ColorOutput::Indexed);
    let mut decoder = options.read_info(std::fs::File::open(path).unwrap()).unwrap();
    let (w, h) = (decoder.width() as usize, decoder.height() as usize);
    let mut screen = vec![0u8; w * h];
    let mut frames = Vec::new();
    while let Some(frame) = decoder.read_next_frame().unwrap() {
        let (l, t, fw) = (frame.left as usize, frame.top as usize, frame.width as usize);
        for (i, &p) in frame.buffer.iter().enumerate() {
            screen[(t + i / fw) * w + l + i % fw] = p;
        }
        frames.push(screen.clone());
    }
    (w, h, frames)
}

fn storm_episode(tmp: &Path, extra: &[&str]) -> (PathBuf, StepsFile, serde_json::Value) {
    let run = train(tmp, "storm");
    let out = tmp.join("episodes");
    let args = ["play", run.to_str().unwrap(), "--seed", "2", "--out", out.to_str().unwrap()];
    ok(&rpgc(&[&args[..], extra].concat()));
    let steps = steps_file(&out.join("episode-0.steps.json"));
    let script: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("episode-0.json")).unwrap())
            .unwrap();
    (out, steps, script)
}

/// STORM cell (x, y): the top-left pixel (8-pixel wall, 22-pixel caption, 40-pixel cells).
fn storm_cell(x: usize, y: usize) -> (usize, usize) {
    (8 + 40 * y, 22 + 8 + 40 * x)
}

#[test]
fn the_gif_has_one_frame_per_state_and_shows_the_reset() {
    let tmp = tempfile::tempdir().unwrap();
    let (out, steps, script) = storm_episode(tmp.path(), &["--gif"]);
    let (w, h, frames) = gif_frames(&out.join("episode-0.gif"));
    assert_eq!(frames.len(), steps.steps.len() + 1);
    assert_eq!((w, h), (216, 22 + 216 + 44));
    let first = &frames[0];
    let px = |(x, y): (usize, usize), dx: usize, dy: usize| first[(y + dy) * w + x + dx];
    // The paper's 5x5 coins: red at (1, 3) and (3, 3), blue at (1, 1) and (3, 1); no spawn
    // cell is a coin cell.
    for cell in [(1, 3), (3, 3)] {
        assert_eq!(px(storm_cell(cell.0, cell.1), 20, 20), colour::RED);
    }
    for cell in [(1, 1), (3, 1)] {
        assert_eq!(px(storm_cell(cell.0, cell.1), 20, 20), colour::BLUE);
    }
    // The agents where the replay script put them: their bodies' corners in seat colours.
    for (seat, body) in [colour::RED, colour::BLUE].into_iter().enumerate() {
        let at = &script["reset"]["agents"][seat];
        let (x, y) = (at[0].as_u64().unwrap() as usize, at[1].as_u64().unwrap() as usize);
        assert_eq!(px(storm_cell(x, y), 8, 8), body, "seat {seat} at ({x}, {y})");
    }
    assert_eq!(px((0, 0), 0, 0), colour::PANEL, "the caption strip");
    assert_ne!(frames[0], frames[frames.len() - 1], "the step counter at least changes");
}

/// An env with no pictures or keys of its own (the repeated coordination game) is watched,
/// played and replayed through the same path as the others, by the defaults its family gets:
/// the GIF and the viewer show its ASCII render, a person types action indices, and every
/// episode file replays to the same rewards.
#[test]
fn an_env_without_pictures_is_watched_played_and_replayed_by_the_defaults() {
    let tmp = tempfile::tempdir().unwrap();
    let run = train(tmp.path(), "repeated:coordination");
    let out = tmp.path().join("episodes");
    let run_s = run.to_str().unwrap();
    let args = ["play", run_s, "--seed", "3", "--gif", "--html", "--png", "--out"];
    ok(&rpgc(&[&args[..], &[out.to_str().unwrap()]].concat()));
    let steps = steps_file(&out.join("episode-0.steps.json"));
    assert_eq!(steps.steps.len(), 3, "the horizon");
    assert_eq!(steps.action_names, ["action 0", "action 1"]);
    let script = std::fs::read_to_string(out.join("episode-0.json")).unwrap();
    assert!(script.contains("\"reset\": null"), "nothing to pin: {script}");
    let lines = ok(&rpgc(&["env", "replay", out.join("episode-0.json").to_str().unwrap()]));
    let rewards: Vec<[f32; 2]> = (lines.lines().skip(1))
        .map(|l| {
            serde_json::from_value(
                serde_json::from_str::<serde_json::Value>(l).unwrap()["reward"].clone(),
            )
            .unwrap()
        })
        .collect();
    assert_eq!(rewards, steps.steps.iter().map(|s| s.reward).collect::<Vec<_>>());
    let (w, h, frames) = gif_frames(&out.join("episode-0.gif"));
    assert_eq!(frames.len(), 4, "the reset and three steps");
    assert_eq!(frames[0][0], colour::PANEL, "the caption strip");
    assert!(frames[0].contains(&colour::INK) && w > 100 && h > 40, "the ASCII render is drawn");
    assert_ne!(frames[0], frames[3], "the step counter changes");
    assert_eq!(std::fs::read_dir(out.join("episode-0-frames")).unwrap().count(), 4);
    let html = std::fs::read_to_string(out.join("episode-0.html")).unwrap();
    assert!(html.contains("\"action_names\":[\"action 0\",\"action 1\"]"), "{}", &html[..200]);

    // A person in seat 0 types action indices; a key that names no action is refused.
    let human = tmp.path().join("human");
    let mut child = common::command(
        tmp.path(),
        None,
        &["play", run_s, "--human", "0", "--seed", "3", "--out", human.to_str().unwrap()],
    )
    .stdin(std::process::Stdio::piped())
    .stdout(std::process::Stdio::piped())
    .spawn()
    .unwrap();
    use std::io::Write as _;
    child.stdin.take().unwrap().write_all(b"7\n1\n1\n0\n").unwrap();
    let played = child.wait_with_output().unwrap();
    let screen = ok(&played);
    assert!(screen.contains("`7` is not a key of this game"), "{screen}");
    assert!(screen.contains("you are agent 0"), "{screen}");
    let steps = steps_file(&human.join("episode-0.steps.json"));
    let mine: Vec<usize> = steps.steps.iter().map(|s| s.actions[0]).collect();
    assert_eq!(mine, [1, 1, 0]);
    assert_eq!(steps.agents[0], "human");
    let replayed = ok(&rpgc(&["env", "replay", human.join("episode-0.json").to_str().unwrap()]));
    assert_eq!(replayed.lines().count(), 4);
}

fn have(program: &str) -> bool {
    Command::new("sh")
        .arg("-c")
        .arg(format!("command -v {program}"))
        .output()
        .is_ok_and(|o| o.status.success())
}

fn chromium(args: &[&str], profile: &Path) -> Output {
    let flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--force-device-scale-factor=1",
        "--hide-scrollbars",
    ];
    let profile = format!("--user-data-dir={}", profile.display());
    Command::new("chromium").args(flags).arg(profile).args(args).output().expect("chromium runs")
}

fn decode_png(path: &Path) -> (usize, usize, Vec<[u8; 3]>) {
    let mut decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    let channels = info.color_type.samples();
    let pixels = buf[..info.buffer_size()].chunks(channels).map(|p| [p[0], p[1], p[2]]).collect();
    (info.width as usize, info.height as usize, pixels)
}

#[test]
fn the_html_viewer_shows_the_chosen_step_in_chromium() {
    if !have("chromium") {
        eprintln!("SKIPPED: chromium is not installed; run .ci/install-browser.sh (CI does)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let (out, steps, _) = storm_episode(tmp.path(), &["--html", "--png"]);
    let page = out.join("episode-0.html");
    let t = 7;
    let url = format!("file://{}#step={t}", page.display());
    let dom = chromium(&["--dump-dom", &url], &tmp.path().join("profile-a"));
    let dom = String::from_utf8_lossy(&dom.stdout).into_owned();
    assert!(dom.contains(&format!("<b id=\"step\">{t}</b>")), "{dom}");
    let name = &steps.action_names[steps.steps[t - 1].actions[0]];
    assert!(dom.contains(&format!("<b id=\"action0\">{name}</b>")), "{dom}");
    let shot = tmp.path().join("shot.png");
    let arg = format!("--screenshot={}", shot.display());
    chromium(&[&arg, "--window-size=900,700", &url], &tmp.path().join("profile-b"));
    let (sw, _, screen) = decode_png(&shot);
    let (fw, fh, frame) = decode_png(&out.join(format!("episode-0-frames/step-{t:04}.png")));
    let (_, _, reset) = decode_png(&out.join("episode-0-frames/step-0000.png"));
    assert_ne!(frame, reset);
    for y in 0..fh {
        for x in 0..fw {
            assert_eq!(screen[y * sw + x], frame[y * fw + x], "pixel ({x}, {y}) of step {t}");
        }
    }
    let bg = PALETTE[colour::BACKGROUND as usize];
    assert_eq!(screen[(fh + 200) * sw + 5], [bg[0], bg[1], bg[2]], "page background below");
}

/// A tmux server of this test's own, on its own socket.
struct Tmux {
    socket: String,
}

impl Tmux {
    fn start(socket: &str, command: &str) -> Tmux {
        let t = Tmux { socket: socket.to_string() };
        t.run(&["new-session", "-d", "-s", "play", "-x", "160", "-y", "50", command]);
        t
    }

    fn run(&self, args: &[&str]) -> String {
        let out = Command::new("tmux").args(["-L", &self.socket]).args(args).output().unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    fn keys(&self, keys: &[&str]) {
        self.run(&[&["send-keys", "-t", "play"][..], keys].concat());
    }

    /// The pane once it shows `text` (panics after 60 s).
    fn wait_for(&self, text: &str) -> String {
        let start = Instant::now();
        loop {
            let pane = self.run(&["capture-pane", "-p", "-t", "play", "-S", "-200"]);
            if pane.contains(text) {
                return pane;
            }
            assert!(start.elapsed() < Duration::from_secs(60), "no `{text}` in:\n{pane}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        self.run(&["kill-server"]);
    }
}

#[test]
fn a_person_plays_in_the_human_seat_under_tmux() {
    if !have("tmux") {
        eprintln!("SKIPPED: tmux is not installed; run .ci/install-browser.sh (CI does)");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_rpgc");
    let pid = std::process::id();
    for env in ["storm", "overcooked:cramped_room", "hanabi:3x3"] {
        let dir = tmp.path().join(env.replace(':', "_"));
        std::fs::create_dir_all(&dir).unwrap();
        let run = train(&dir, env);
        let out = dir.join("episodes");
        let command = format!(
            "{bin} play {} --human 1 --seed 4 --out {}; echo EXIT=$?; sleep 60",
            run.display(),
            out.display()
        );
        let tmux = Tmux::start(&format!("rpgc-play-{pid}-{}", env.replace(':', "_")), &command);
        let pane = tmux.wait_for("move>");
        assert!(pane.contains("legal moves"), "{pane}");
        tmux.keys(&["zz", "Enter"]);
        tmux.wait_for("`zz` is not a key of this game");
        match env {
            "storm" => {
                assert!(pane.contains("you are agent 1") && pane.contains("forward"), "{pane}");
                // Twenty steps forward (arrow key and letter), then the episode is over.
                for k in 0..20 {
                    tmux.keys(&[if k % 2 == 0 { "Up" } else { "w" }, "Enter"]);
                }
                let done = tmux.wait_for("EXIT=0");
                assert!(done.contains("episode 0: 20 steps"), "{done}");
                let script: serde_json::Value = serde_json::from_str(
                    &std::fs::read_to_string(out.join("episode-0.json")).unwrap(),
                )
                .unwrap();
                let actions = script["actions"].as_array().unwrap();
                assert_eq!(actions.len(), 20);
                assert!(actions.iter().all(|a| a[1] == 2), "seat 1 always went forward");
            }
            "overcooked:cramped_room" => {
                assert!(pane.contains("interact"), "{pane}");
                assert!(pane.contains("step 0/400"), "{pane}");
                tmux.keys(&["e", "Enter"]);
                tmux.wait_for("step 1/400");
            }
            _ => {
                // Seat 1 moves after the agent's first move and sees its own hand only
                // through hints; the no-op is refused when it is their turn.
                assert!(pane.contains("you     (seat 1): 1:##["), "{pane}");
                assert!(pane.contains("last move: player 0"), "{pane}");
                tmux.keys(&["-", "Enter"]);
                tmux.wait_for("`-` (no-op) is not legal now");
            }
        }
        tmux.keys(&["q", "Enter"]);
        if env != "storm" {
            let done = tmux.wait_for("EXIT=1");
            assert!(done.contains("the player quit"), "{done}");
        }
    }
}
