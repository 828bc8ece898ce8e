//! Overcooked against JaxMARL 0.2.0: every recorded episode of every layout replays through
//! `env::replay` (the code path of `rpgc env replay`) and must reproduce JaxMARL's
//! observations (bitwise, through a digest of every state and in full for one episode per
//! layout), legal masks, rewards, shaped rewards and dones. The fixtures come from
//! `tests/fixtures/overcooked/generate.py`.

use std::path::PathBuf;

use rpgc::env::{self, ReplayRecord, ReplayScript};
use serde::Deserialize;

const LAYOUTS: [&str; 5] =
    ["cramped_room", "asymm_advantages", "coord_ring", "forced_coord", "counter_circuit"];

#[derive(Deserialize)]
struct Fixture {
    env: String,
    jaxmarl: String,
    episodes: Vec<Episode>,
}

/// One agent's observation as `(index, value)` pairs of its nonzero entries.
type SparseObs = Vec<(usize, f32)>;

#[derive(Deserialize)]
struct Episode {
    policy: String,
    reset: serde_json::Value,
    actions: Vec<[i64; 2]>,
    reward: Vec<[f32; 2]>,
    shaped_reward: Vec<[f32; 2]>,
    done: Vec<u8>,
    legal: Vec<u32>,
    obs_digest: Vec<String>,
    #[serde(default)]
    obs: Option<Vec<[SparseObs; 2]>>,
}

/// FNV-1a 64 over the little-endian f32 bytes of agent 0's observation then agent 1's,
/// as the generator computes it.
fn digest(obs: &[Vec<f32>; 2]) -> String {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for value in obs.iter().flatten() {
        for byte in value.to_le_bytes() {
            hash ^= u64::from(byte);
            hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    format!("{hash:016x}")
}

fn mask(legal: &[bool]) -> u32 {
    legal.iter().enumerate().map(|(a, &l)| u32::from(l) << a).sum()
}

fn load(layout: &str) -> Fixture {
    let path: PathBuf =
        [env!("CARGO_MANIFEST_DIR"), "tests", "fixtures", "overcooked", &format!("{layout}.json")]
            .iter()
            .collect();
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn check_layout(layout: &str) {
    let fixture = load(layout);
    assert_eq!(fixture.env, format!("overcooked:{layout}"));
    assert_eq!(fixture.jaxmarl, "0.2.0");
    let uniform = fixture.episodes.iter().filter(|e| e.policy == "uniform").count();
    assert!(uniform >= 50, "{layout}: only {uniform} uniformly random episodes");
    assert!(fixture.episodes.len() > uniform, "{layout}: no cook episodes");
    let obs_dim = env::list().into_iter().find(|s| s.name == fixture.env).unwrap().obs_dim;
    let mut full_episodes = 0;
    let (mut deliveries, mut shaped_events) = (0, 0);
    for (e, episode) in fixture.episodes.iter().enumerate() {
        let script = ReplayScript {
            env: fixture.env.clone(),
            reset: episode.reset.clone(),
            actions: episode.actions.clone(),
        };
        let records: Vec<ReplayRecord> =
            env::replay(&script, false).unwrap_or_else(|err| panic!("{layout} episode {e}: {err}"));
        let steps = episode.actions.len();
        assert_eq!(steps, 400, "{layout} episode {e}: JaxMARL episodes last 400 steps");
        assert_eq!(records.len(), steps + 1, "{layout} episode {e}: one record per state");
        for (t, record) in records.iter().enumerate() {
            let at = format!("{layout} episode {e} t {t}");
            assert_eq!(record.t, t);
            assert_eq!(record.obs[0].len(), obs_dim, "{at}");
            assert_eq!(digest(&record.obs), episode.obs_digest[t], "{at}: observation differs");
            let legal = mask(&record.legal[0]) | mask(&record.legal[1]) << 6;
            assert_eq!(legal, episode.legal[t], "{at}: legal masks");
            if t == 0 {
                assert!(record.reward.is_none() && record.done.is_none(), "{at}");
                continue;
            }
            let (reward, shaped) = (record.reward.unwrap(), record.shaped_reward.unwrap());
            assert_eq!(reward.map(f32::to_bits), episode.reward[t - 1].map(f32::to_bits), "{at}");
            assert_eq!(
                shaped.map(f32::to_bits),
                episode.shaped_reward[t - 1].map(f32::to_bits),
                "{at}: shaped reward"
            );
            assert_eq!(record.done, Some(episode.done[t - 1] == 1), "{at}");
            deliveries += usize::from(reward[0] > 0.0);
            shaped_events += shaped.iter().filter(|&&s| s > 0.0).count();
        }
        if let Some(full) = &episode.obs {
            full_episodes += 1;
            assert_eq!(full.len(), records.len());
            for (t, (sparse, record)) in full.iter().zip(&records).enumerate() {
                for (agent, pairs) in sparse.iter().enumerate() {
                    let mut expected = vec![0.0f32; obs_dim];
                    for &(index, value) in pairs {
                        expected[index] = value;
                    }
                    let same = expected
                        .iter()
                        .zip(&record.obs[agent])
                        .all(|(a, b)| a.to_bits() == b.to_bits());
                    assert!(
                        same,
                        "{layout} episode {e} t {t} agent {agent}: full observation differs"
                    );
                }
            }
        }
    }
    assert!(full_episodes >= 1, "{layout}: no episode with full observations");
    // The fixtures must exercise the scoring rules, not only walking about.
    assert!(
        deliveries > 0 && shaped_events > 0,
        "{layout}: {deliveries} deliveries, {shaped_events} shaped"
    );
}

#[test]
fn cramped_room_matches_jaxmarl() {
    check_layout(LAYOUTS[0]);
}

#[test]
fn asymm_advantages_matches_jaxmarl() {
    check_layout(LAYOUTS[1]);
}

#[test]
fn coord_ring_matches_jaxmarl() {
    check_layout(LAYOUTS[2]);
}

#[test]
fn forced_coord_matches_jaxmarl() {
    check_layout(LAYOUTS[3]);
}

#[test]
fn counter_circuit_matches_jaxmarl() {
    check_layout(LAYOUTS[4]);
}

/// The digest is FNV-1a 64 as published (test vectors of the reference implementation).
#[test]
fn digest_is_fnv1a_64() {
    let fnv = |bytes: &[u8]| {
        let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
        for &b in bytes {
            hash ^= u64::from(b);
            hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
        hash
    };
    assert_eq!(fnv(b""), 0xcbf2_9ce4_8422_2325);
    assert_eq!(fnv(b"a"), 0xaf63_dc4c_8601_ec8c);
    let one = [vec![1.0f32], vec![]];
    assert_eq!(digest(&one), format!("{:016x}", fnv(&1.0f32.to_le_bytes())));
}
