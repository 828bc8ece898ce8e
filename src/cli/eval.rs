//! `rpgc eval`: cross-play of trained runs' agents, printed and written as a long-format CSV
//! and a heatmap.

use std::path::PathBuf;

use super::CliResult;
use crate::cli::Exit;

/// Arguments of `rpgc eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Run directories.
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Parallel episodes per pair.
    #[arg(long, default_value_t = 1024)]
    pub envs: usize,
    /// Seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// CSV output (default `<first run>/crossplay.csv`); the heatmaps `crossplay.svg` and
    /// `crossplay.png` go into the same folder.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Output folder, made when missing, as every command's `--out`: `OUT/crossplay.csv` and
    /// its heatmaps beside it (the same as `--csv OUT/crossplay.csv`).
    #[arg(long, conflicts_with = "csv")]
    pub out: Option<PathBuf>,
    /// Refuse a cross-play whose rollouts would need more than this many GiB (a finite
    /// positive number).
    #[arg(long, default_value_t = 8.0, value_parser = finite_positive)]
    pub max_memory_gib: f32,
}

/// `rpgc eval`: check the batch fits, play every pair, write the grid's CSV and plots.
pub fn eval(args: EvalArgs) -> CliResult {
    if args.envs == 0 {
        miette::bail!("--envs must be positive");
    }
    crate::run::plan::check_eval(&args.runs[0], args.envs, args.max_memory_gib)?;
    let csv = match (&args.csv, &args.out) {
        (Some(csv), _) => csv.clone(),
        (None, Some(out)) => {
            std::fs::create_dir_all(out).map_err(|e| crate::io::WriteError {
                path: out.display().to_string(),
                reason: e.to_string(),
            })?;
            crate::run::Dir::new(out).crossplay_path("csv")
        }
        (None, None) => crate::run::Dir::new(&args.runs[0]).crossplay_path("csv"),
    };
    // Before the evaluation, which can take long: its outputs must be able to land.
    crate::io::check_writable(&csv)?;
    let grid = crate::eval::cross_play(&args.runs, args.envs, args.seed)?;
    print!("{}", grid.render());
    grid.write_csv(&csv)?;
    println!("cross-play grid: {}", csv.display());
    for ext in ["svg", "png"] {
        let path = crate::run::Dir::crossplay_beside(&csv, ext);
        grid.heatmap(&path)?;
        println!("cross-play plot: {}", path.display());
    }
    Ok(Exit::SUCCESS)
}

/// A finite positive number: NaN or infinity would turn the memory guard off.
fn finite_positive(text: &str) -> Result<f32, String> {
    match text.parse::<f32>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        Ok(_) => Err("must be a finite positive number of GiB".into()),
        Err(e) => Err(e.to_string()),
    }
}
