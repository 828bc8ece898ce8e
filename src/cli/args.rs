//! Argument parsers shared by every subcommand: one `--set NAME=VALUE` parser with one
//! validation, `--load NAME=RUN_DIR`, and `--updates` within its bound.

/// `--set NAME=VALUE`: a spec param (an identifier) and a finite number.
pub fn parse_set(s: &str) -> Result<(String, f64), String> {
    let (k, v) = s.split_once('=').ok_or_else(|| format!("`{s}` is not of the form NAME=VALUE"))?;
    let k = k.trim();
    crate::compile::check_set(k, 0.0)?;
    let v: f64 = v.trim().parse().map_err(|_| format!("`{}` is not a number", v.trim()))?;
    crate::compile::check_set(k, v)?;
    Ok((k.to_string(), v))
}

/// `--updates N`: a count of at most [`MAX_UPDATES`](crate::train::config::MAX_UPDATES).
pub fn parse_updates(s: &str) -> Result<usize, String> {
    let max = crate::train::config::MAX_UPDATES;
    let n: u128 = s.trim().parse().map_err(|_| format!("`{s}` is not a count of updates"))?;
    if n > max as u128 {
        return Err(format!("`{s}` is past the bound: at most {max} updates per run"));
    }
    Ok(n as usize)
}

/// `--load NAME=RUN_DIR` (or `NAME=RUN_DIR:AGENT`).
pub fn parse_load(s: &str) -> Result<crate::run::FixedLoad, String> {
    s.parse().map_err(|e: crate::run::AgentError| e.to_string())
}

/// `--cfg KEY=VALUE`: a config key and its value as RON text (typed when the config reads it).
pub fn parse_cfg(text: &str) -> Result<(String, String), String> {
    let (key, value) = text.split_once('=').ok_or("expected KEY=VALUE, e.g. num_envs=16")?;
    let key = key.trim();
    if key.is_empty() || !key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
        return Err(format!("`{key}` is not a config key"));
    }
    Ok((key.to_string(), value.trim().to_string()))
}

/// `--set` as every subcommand takes it.
#[derive(Debug, clap::Args)]
pub struct SetArgs {
    /// Override a param of the spec, e.g. `--set eps=0.2` (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE", value_parser = parse_set)]
    pub sets: Vec<(String, f64)>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_are_identifiers_and_finite_numbers() {
        assert_eq!(parse_set(" eps = 0.5 "), Ok(("eps".into(), 0.5)));
        assert!(parse_set("eps").is_err());
        assert!(parse_set("=1").is_err());
        assert!(parse_set("a-b=1").is_err());
        assert!(parse_set("eps=x").unwrap_err().contains("not a number"));
        assert!(parse_set("eps=inf").unwrap_err().contains("finite"));
        assert!(parse_set("eps=NaN").unwrap_err().contains("finite"));
    }

    #[test]
    fn updates_are_counts_within_their_bound() {
        assert_eq!(parse_updates("100000000"), Ok(100_000_000));
        assert!(parse_updates("100000001").unwrap_err().contains("at most 100000000"));
        assert!(parse_updates("99999999999999999999999").unwrap_err().contains("at most"));
        assert!(parse_updates("-1").is_err() && parse_updates("x").is_err());
    }

    #[test]
    fn loads_need_a_name_and_a_dir() {
        let load = crate::run::FixedLoad::new("v", crate::run::AgentSource::agent("runs/a", "b"));
        assert_eq!(parse_load("v=runs/a:b"), Ok(load));
        let plain = crate::run::FixedLoad::new("v", crate::run::AgentSource::run("runs/a"));
        assert_eq!(parse_load(" v = runs/a "), Ok(plain));
        assert!(parse_load("v=runs/a:").is_err() && parse_load("v=:b").is_err());
        assert!(parse_load("v=").is_err() && parse_load("=d").is_err() && parse_load("v").is_err());
    }
}
