//! `rpgc play`: watch trained agents (or take a seat yourself) and keep the episodes as
//! replay scripts, step records, GIFs, PNG frames and HTML viewers.

use std::path::{Path, PathBuf};

use super::CliResult;
use crate::cli::Exit;
use crate::view::{self, human::Human, Mode, Player, ViewError};

/// Arguments of `rpgc play`.
#[derive(Debug, clap::Args)]
pub struct PlayArgs {
    /// Agents `RUN[:AGENT]`: one plays both seats, two play seat 0 and seat 1.
    #[arg(required = true, num_args = 1..=2, value_name = "RUN[:AGENT]")]
    pub agents: Vec<String>,
    /// Which of the given agents sits in seat 0 and in seat 1, e.g. `1,0` to swap two agents
    /// (default `0,1`, or `0,0` for one agent).
    #[arg(long, value_name = "A,B", value_parser = parse_seats)]
    pub seats: Option<[usize; 2]>,
    /// Play the most probable legal action.
    #[arg(long, conflicts_with = "sample")]
    pub greedy: bool,
    /// Sample actions from the policies (the default).
    #[arg(long)]
    pub sample: bool,
    /// Number of episodes.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Seed of the resets and the sampled actions.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Also write an animated GIF per episode.
    #[arg(long)]
    pub gif: bool,
    /// Also write an HTML viewer per episode.
    #[arg(long)]
    pub html: bool,
    /// Also write every frame as a PNG (`episode-K-frames/step-NNNN.png`).
    #[arg(long)]
    pub png: bool,
    /// Output directory (default `runs/episodes`, or where that holds files already, a fresh
    /// `runs/episodes-<UTC stamp>`). An episode file already there is never overwritten: the
    /// command is refused instead.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Refuse to play more episodes than fit in this many GiB (estimated from the first
    /// episode's files).
    #[arg(long, default_value_t = 4.0)]
    pub max_disk_gib: f64,
    /// Take seat SEAT (0 or 1) yourself, in the terminal; the agent plays the other seat.
    #[arg(long, value_name = "SEAT", value_parser = clap::value_parser!(u8).range(0..2))]
    pub human: Option<u8>,
}

fn parse_seats(s: &str) -> Result<[usize; 2], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    match parts.as_slice() {
        [a, b] => {
            let seat =
                |x: &str| x.parse::<usize>().map_err(|_| format!("`{x}` is not an agent index"));
            Ok([seat(a)?, seat(b)?])
        }
        _ => Err(format!("`{s}`: expected two agent indices, e.g. 0,1")),
    }
}

/// Bytes of `path`: a file's length, or a folder's files' lengths summed.
fn disk_bytes(path: &std::path::Path) -> u64 {
    match std::fs::read_dir(path) {
        Ok(entries) => entries.flatten().map(|e| disk_bytes(&e.path())).sum(),
        Err(_) => path.metadata().map_or(0, |m| m.len()),
    }
}

/// After the first episode: refuse (removing what it wrote) when `--episodes` like it would
/// not fit in `--max-disk-gib`.
fn check_disk(
    args: &PlayArgs,
    out: &Path,
    written: &[String],
    created: bool,
) -> miette::Result<()> {
    let first: u64 = written.iter().map(|f| disk_bytes(&out.join(f))).sum();
    let gib = first as f64 * args.episodes as f64 / f64::from(1u32 << 30);
    if gib <= args.max_disk_gib {
        return Ok(());
    }
    for f in written {
        let path = out.join(f);
        let _ = std::fs::remove_dir_all(&path).or_else(|_| std::fs::remove_file(&path));
    }
    if created {
        let _ = std::fs::remove_dir(out);
    }
    miette::bail!(
        "--episodes {}: about {gib:.1} GiB of files ({first} bytes per episode), more than \
         --max-disk-gib {}: play fewer episodes or raise --max-disk-gib",
        args.episodes,
        args.max_disk_gib
    )
}

/// Which given agent sits in each seat.
fn seating(args: &PlayArgs) -> Result<[usize; 2], ViewError> {
    let n = args.agents.len();
    let seats = args.seats.unwrap_or(if n == 1 { [0, 0] } else { [0, 1] });
    if let Some(&bad) = seats.iter().find(|&&i| i >= n) {
        return Err(ViewError::Agent(format!("--seats: agent {bad} is not given ({n} given)")));
    }
    Ok(seats)
}

/// The name endings after `episode-K` of the files each episode of `args` writes.
fn episode_suffixes(args: &PlayArgs) -> Vec<&'static str> {
    let mut suffixes = vec![".json", ".steps.json"];
    for (wanted, suffix) in [(args.gif, ".gif"), (args.html, ".html"), (args.png, "-frames")] {
        if wanted {
            suffixes.push(suffix);
        }
    }
    suffixes
}

/// Refuse, before anything is played, an `out` that already holds a file this command
/// would write: episodes are never overwritten. The folder is listed once, so the check
/// costs nothing however many episodes are asked for.
fn check_unwritten(args: &PlayArgs, out: &Path) -> Result<(), ViewError> {
    let Ok(entries) = std::fs::read_dir(out) else { return Ok(()) };
    let suffixes = episode_suffixes(args);
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix("episode-") else { continue };
        let digits = rest.find(|c: char| !c.is_ascii_digit()).unwrap_or(rest.len());
        let (k, suffix) = rest.split_at(digits);
        // `episode-K` as play names it: K in range, written without leading zeros.
        let ours = (k == "0" || !k.starts_with('0'))
            && k.parse::<u64>().is_ok_and(|k| k < args.episodes)
            && suffixes.contains(&suffix);
        if ours {
            return Err(ViewError::Io {
                path: out.join(&name).display().to_string(),
                reason: "exists; play never overwrites an episode: pass another --out, or \
                         leave --out out for a fresh folder under runs/"
                    .into(),
            });
        }
    }
    Ok(())
}

/// `rpgc play`: roll the agents out, writing each episode's files into a folder of its own.
pub fn play(args: PlayArgs) -> CliResult {
    let mode = if args.greedy { Mode::Greedy } else { Mode::Sample };
    let seats = seating(&args)?;
    let sources = seats.map(|i| args.agents[i].as_str());
    let [a, b] = view::load_pair(sources, mode)?;
    let env = a.env.clone();
    let out = match &args.out {
        Some(out) => out.clone(),
        None => crate::io::fresh_dir(Path::new("runs/episodes")),
    };
    check_unwritten(&args, &out)?;
    let created = !out.exists();
    std::fs::create_dir_all(&out).map_err(|e| ViewError::io(&out, e))?;
    for k in 0..args.episodes {
        let (mut env_rng, mut act_rng) = view::episode_rngs(args.seed, k);
        let (mut a, mut b) = (a.clone(), b.clone());
        let episode = match args.human {
            None => view::play(&env, [&mut a, &mut b], &mut env_rng, &mut act_rng, |_, _| {})?,
            Some(seat) => {
                let names = view::State::start(&env, &mut env_rng.clone())?.action_names();
                let stdin = std::io::stdin();
                let mut person = Human::new(stdin.lock(), std::io::stdout(), names);
                let players: [&mut dyn Player; 2] =
                    if seat == 0 { [&mut person, &mut b] } else { [&mut a, &mut person] };
                let episode = view::play(&env, players, &mut env_rng, &mut act_rng, |_, _| {})?;
                if let Some(last) = episode.states.last() {
                    print!("\x1b[2J\x1b[H{}", view::human::board(last, seat as usize));
                }
                episode
            }
        };
        let stem = format!("episode-{k}");
        episode.write_files(&out, &stem)?;
        let mut written = vec![format!("{stem}.json"), format!("{stem}.steps.json")];
        if args.gif || args.html || args.png {
            let frames = episode.frames();
            if args.gif {
                episode.write_gif(&out.join(format!("{stem}.gif")), &frames)?;
                written.push(format!("{stem}.gif"));
            }
            if args.html {
                let title = format!(
                    "{} vs {} on {} (episode {k})",
                    episode.steps.agents[0], episode.steps.agents[1], env
                );
                episode.write_html(&out.join(format!("{stem}.html")), &title, &frames)?;
                written.push(format!("{stem}.html"));
            }
            if args.png {
                episode.write_pngs(&out.join(format!("{stem}-frames")), &frames)?;
                written.push(format!("{stem}-frames/"));
            }
        }
        if k == 0 && args.episodes > 1 {
            check_disk(&args, &out, &written, created)?;
        }
        let r = episode.steps.returns;
        println!(
            "episode {k}: {} steps, returns {} / {} -> {}: {}",
            episode.steps.steps.len(),
            r[0],
            r[1],
            out.display(),
            written.join(", ")
        );
    }
    Ok(Exit::SUCCESS)
}
