//! Fuzz target: any bytes as a training config, read the way `rpgc train` reads them. As a
//! `--config` file (any subset of keys) over every env family's defaults, then the checks
//! `run::plan` runs before anything is allocated: `Config::validate`, the memory guard for a
//! self-play and a manipulator spec, and the env made with the file's `env_options`. As a run
//! dir's `config.ron` (the whole config, read on `--resume` and by `rpgc eval`): a config that
//! reads must write back to text that reads to the same config.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use rpgc::compile::Schedule;
use rpgc::env::{EnvSpec, FAMILIES};
use rpgc::train::config::ron_options;
use rpgc::run::plan::check_memory;
use rpgc::train::{Config, ConfigFile};

/// One env of each family (with its spec), and two shipped specs' schedules.
struct Fixture {
    envs: Vec<(&'static str, String, EnvSpec)>,
    schedules: Vec<Schedule>,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let envs = FAMILIES
            .iter()
            .map(|f| {
                let name = f.variants()[0].name.clone();
                let env = rpgc::env::make(&name, 1, 0, &Default::default()).expect("env");
                (f.name(), name, env.spec().clone())
            })
            .collect();
        let schedules = ["sp", "ad_rpg"]
            .iter()
            .map(|n| {
                let src = rpgc::compile::builtin_source(n).expect("shipped spec");
                rpgc::compile::compile_source(n, src, &[]).expect("compiles")
            })
            .collect();
        Fixture { envs, schedules }
    })
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let fx = fixture();
    if let Ok(file) = ron_options().from_str::<ConfigFile>(text) {
        for (family, name, spec) in &fx.envs {
            for schedule in &fx.schedules {
                let mut config = Config::defaults(family, spec.default_shaped_reward_factor);
                if schedule.is_self_play() {
                    config = config.for_self_play(family);
                }
                config.apply(file.clone());
                if config.validate().is_err() || check_memory(schedule, &config, spec).is_err() {
                    continue;
                }
                // One env only: the batch size is the memory guard's business, checked above.
                let _ = rpgc::env::make(name, 1, config.seed, &config.rollout.env_options);
            }
        }
    }
    if let Ok(config) = ron_options().from_str::<Config>(text) {
        let _ = config.validate();
        // How the run dir writes `config.ron`.
        let written = ron::ser::to_string_pretty(&config, ron::ser::PrettyConfig::default())
            .expect("a config that reads can be written");
        let back: Config = ron_options().from_str(&written).expect("a written config.ron reads");
        let again = ron::ser::to_string_pretty(&back, ron::ser::PrettyConfig::default())
            .expect("written again");
        assert_eq!(written, again, "config.ron does not round-trip");
    }
});
