//! Tests of the STORM rules, observation and state snapshots in [`super`].

use super::*;
use crate::env::storm::{lookup, Pinned};
use rand::SeedableRng;

fn variant(name: &str) -> &'static Variant {
    lookup(name).expect("registered")
}

fn at(x: i8, y: i8, dir: u8) -> Pos {
    Pos { x, y, dir }
}

fn no_draws() -> Pinned {
    Pinned::new(Vec::new(), Vec::new())
}

fn obs(game: &Storm, agent: usize) -> Vec<f32> {
    let mut out = vec![f32::NAN; OBS_DIM];
    game.write_obs(agent, &mut out);
    out
}

/// The 10 channels of window cell [i][j].
fn cell(obs: &[f32], i: usize, j: usize) -> &[f32] {
    let base = (i * OBS_SIZE + j) * CHANNELS;
    &obs[base..base + CHANNELS]
}

fn one_hot(k: usize) -> [f32; CHANNELS] {
    let mut v = [0.0; CHANNELS];
    v[k] = 1.0;
    v
}

fn step(game: &mut Storm, actions: [usize; 2], draws: &mut Pinned) -> StepOutcome {
    game.advance(actions, draws).expect("no draw needed")
}

#[test]
fn left_turns_add_one_and_right_turns_subtract_one() {
    let mut g = Storm::with_agents(variant(""), [at(2, 0, 0), at(2, 4, 2)]);
    step(&mut g, [LEFT, RIGHT], &mut no_draws());
    assert_eq!(g.agents(), [at(2, 0, 1), at(2, 4, 1)]);
    step(&mut g, [RIGHT, RIGHT], &mut no_draws());
    step(&mut g, [RIGHT, STAY], &mut no_draws());
    assert_eq!(g.agents(), [at(2, 0, 3), at(2, 4, 0)]);
}

#[test]
fn forward_follows_the_facing_direction_and_walls_stop_it() {
    let mut g = Storm::with_agents(variant(""), [at(0, 2, 3), at(4, 2, 1)]);
    step(&mut g, [FORWARD, FORWARD], &mut no_draws());
    assert_eq!(g.agents(), [at(0, 2, 3), at(4, 2, 1)]);
    let mut g = Storm::with_agents(variant(""), [at(0, 2, 0), at(4, 2, 2)]);
    step(&mut g, [FORWARD, FORWARD], &mut no_draws());
    assert_eq!(g.agents(), [at(0, 3, 0), at(4, 1, 2)]);
}

#[test]
fn stepping_on_a_coin_picks_it_up_until_the_next_soft_reset() {
    // Blue coins at (1,1) and (3,1), red coins at (1,3) and (3,3).
    let mut g = Storm::with_agents(variant(""), [at(1, 0, 0), at(3, 4, 2)]);
    step(&mut g, [FORWARD, FORWARD], &mut no_draws());
    assert_eq!(g.inventory(), [[0, 1], [1, 0]]);
    step(&mut g, [FORWARD, FORWARD], &mut no_draws());
    assert_eq!(g.item(1, 1), EMPTY);
    assert_eq!(g.item(3, 3), EMPTY);
    assert_eq!(g.inventory(), [[0, 1], [1, 0]]);
    let mut draws = Pinned::new(vec![[at(0, 0, 0), at(4, 4, 0)]], Vec::new());
    g.soft_reset(&mut draws).expect("pinned");
    assert_eq!((g.item(1, 1), g.item(3, 3)), (BLUE_COIN, RED_COIN));
    assert_eq!(g.inventory(), [[0, 0], [0, 0]]);
}

#[test]
fn a_mover_into_a_standing_agent_reverts() {
    let mut g = Storm::with_agents(variant(""), [at(2, 0, 0), at(2, 1, 0)]);
    step(&mut g, [FORWARD, STAY], &mut no_draws());
    assert_eq!(g.agents(), [at(2, 0, 0), at(2, 1, 0)]);
    let mut g = Storm::with_agents(variant(""), [at(2, 0, 0), at(2, 1, 2)]);
    step(&mut g, [LEFT, FORWARD], &mut no_draws());
    assert_eq!(g.agents(), [at(2, 0, 1), at(2, 1, 2)]);
}

#[test]
fn when_both_move_onto_one_cell_the_flip_decides() {
    for (flip, want) in [(true, [at(2, 1, 0), at(2, 2, 2)]), (false, [at(2, 0, 0), at(2, 1, 2)])] {
        let mut g = Storm::with_agents(variant(""), [at(2, 0, 0), at(2, 2, 2)]);
        let mut draws = Pinned::new(Vec::new(), vec![flip]);
        step(&mut g, [FORWARD, FORWARD], &mut draws);
        assert_eq!(g.agents(), want);
    }
    let mut g = Storm::with_agents(variant(""), [at(2, 0, 0), at(2, 2, 2)]);
    assert!(g.advance([FORWARD, FORWARD], &mut no_draws()).is_err(), "needs a flip");
}

#[test]
fn agents_may_swap_cells() {
    let mut g = Storm::with_agents(variant(""), [at(2, 1, 0), at(2, 2, 2)]);
    step(&mut g, [FORWARD, FORWARD], &mut no_draws());
    assert_eq!(g.agents(), [at(2, 2, 0), at(2, 1, 2)]);
    assert_eq!((g.item(2, 2), g.item(2, 1)), (RED_AGENT, BLUE_AGENT));
}

#[test]
fn zap_cells_are_ahead_two_ahead_and_both_sides_with_the_fallback() {
    let g = Storm::with_agents(variant(""), [at(2, 1, 0), at(4, 4, 0)]);
    // Facing +y: right is STEP[1] = +x, left is STEP[3] = −x.
    assert_eq!(g.zap_cells(at(2, 1, 0)), [(2, 2), (2, 3), (3, 2), (1, 2)]);
    // In a corner facing +y the left cell is off the grid and falls back to 1 ahead.
    assert_eq!(g.zap_cells(at(0, 0, 0)), [(0, 1), (0, 2), (1, 1), (0, 1)]);
    // Facing +x from (0,4): right is STEP[2] = −y, left (+y) is off the grid.
    assert_eq!(g.zap_cells(at(0, 4, 1)), [(1, 4), (2, 4), (1, 3), (1, 4)]);
    // Facing a wall every cell clips or falls back onto the agent's own cell.
    assert_eq!(g.zap_cells(at(0, 4, 0)), [(0, 4); 4]);
}

#[test]
fn markers_go_on_empty_zap_cells_and_last_one_observation() {
    let mut g = Storm::with_agents(variant(""), [at(2, 2, 3), at(4, 4, 0)]);
    // Facing −x from (2,2): (1,2), (0,2), right (1,3) is a red coin, left (1,1) a blue one.
    step(&mut g, [INTERACT, STAY], &mut no_draws());
    assert_eq!((g.item(1, 2), g.item(0, 2)), (MARKER, MARKER));
    assert_eq!((g.item(1, 3), g.item(1, 1)), (RED_COIN, BLUE_COIN));
    let o = obs(&g, 0);
    assert_eq!(cell(&o, 2, 1), one_hot(5));
    assert_eq!(cell(&o, 2, 2), one_hot(5));
    step(&mut g, [STAY, STAY], &mut no_draws());
    assert_eq!((g.item(1, 2), g.item(0, 2)), (EMPTY, EMPTY));
}

#[test]
fn zapping_a_partner_needs_both_inventories_then_pays_the_colour_match() {
    let mut g = Storm::with_agents(variant(""), [at(2, 1, 0), at(2, 3, 0)]);
    g.inventory = [[1, 1], [0, 0]];
    let out = step(&mut g, [INTERACT, STAY], &mut no_draws());
    assert_eq!((out.reward, g.freeze()), ([0.0, 0.0], -1));
    g.inventory = [[1, 1], [2, 0]];
    let out = step(&mut g, [INTERACT, STAY], &mut no_draws());
    // p = (1/2, 1/2), q = (1, 0): the colours match with probability 1/2.
    assert_eq!(out.reward, [0.5, 0.5]);
    assert_eq!(g.freeze(), 5);
    // The partner zapping works too, from its own zap cells (agent 0 2 ahead of it).
    let mut g = Storm::with_agents(variant(""), [at(2, 1, 0), at(2, 3, 2)]);
    g.inventory = [[0, 3], [0, 1]];
    let out = step(&mut g, [STAY, INTERACT], &mut no_draws());
    assert_eq!(out.reward, [1.0, 1.0]);
}

#[test]
fn an_interaction_freezes_both_for_five_steps_then_soft_resets() {
    let mut g = Storm::with_agents(variant(""), [at(2, 1, 0), at(2, 2, 0)]);
    g.inventory = [[1, 0], [1, 0]];
    g.grid[g.index(1, 3)] = EMPTY;
    step(&mut g, [INTERACT, STAY], &mut no_draws());
    let before = g.agents();
    let respawn = [at(0, 0, 2), at(4, 4, 1)];
    let mut draws = Pinned::new(vec![respawn], Vec::new());
    for k in 1..=5 {
        // While frozen the partner's inventory is visible and actions do nothing.
        assert_eq!(obs(&g, 0)[OBS_DIM - 2..], [1.0, 0.0]);
        let out = step(&mut g, [FORWARD, INTERACT], &mut draws);
        assert_eq!(out.reward, [0.0, 0.0]);
        if k < 5 {
            assert_eq!((g.agents(), g.freeze()), (before, 5 - k as i8));
        }
    }
    assert_eq!((g.agents(), g.freeze(), g.inventory()), (respawn, -1, [[0, 0], [0, 0]]));
    assert_eq!(g.item(1, 3), RED_COIN, "coins are back");
    assert_eq!(obs(&g, 0)[OBS_DIM - 6..], [0.0; 6]);
}

#[test]
fn the_episode_ends_after_its_length_with_a_zero_last_reward() {
    let mut g = Storm::with_agents(variant(""), [at(2, 1, 0), at(2, 2, 0)]);
    for _ in 0..19 {
        assert!(!step(&mut g, [STAY, STAY], &mut no_draws()).done);
    }
    g.inventory = [[1, 0], [1, 0]];
    let out = step(&mut g, [INTERACT, STAY], &mut no_draws());
    assert!(out.done);
    assert_eq!((out.reward, g.freeze()), ([0.0, 0.0], 5), "interacted, but reward forced to 0");
}

#[test]
fn the_window_is_egocentric_with_self_and_other_swapped_for_agent_1() {
    // Agent 0 at (2,0) facing +y; agent 1 at (2,2) facing −y, so 2 ahead of agent 0.
    let g = Storm::with_agents(variant(""), [at(2, 0, 0), at(2, 2, 2)]);
    let o0 = obs(&g, 0);
    assert_eq!(cell(&o0, 2, 0), one_hot(0));
    let mut partner = one_hot(1);
    partner[6 + 2] = 1.0; // relative orientation (2 − 0) mod 4
    assert_eq!(cell(&o0, 2, 2), partner);
    assert_eq!(cell(&o0, 1, 1), one_hot(3), "blue coin at (1,1)");
    assert_eq!(cell(&o0, 3, 3), one_hot(2), "red coin at (3,3)");
    assert_eq!(cell(&o0, 2, 1), [0.0; CHANNELS]);
    let o1 = obs(&g, 1);
    assert_eq!(cell(&o1, 2, 0), one_hot(0), "agent 1 sees itself in the self channel");
    assert_eq!(cell(&o1, 2, 2), partner);
    // Facing −y from (2,2), window cell [i][j] is (4 − i, 2 − j).
    assert_eq!(cell(&o1, 1, 1), one_hot(3), "blue coin at (3,1)");
    assert_eq!(cell(&o1, 3, 1), one_hot(3), "blue coin at (1,1)");
    // Walls outside the grid: facing −x from (0,0), cell [i][j] is (−j, i − 2).
    let g = Storm::with_agents(variant(""), [at(0, 0, 3), at(4, 4, 1)]);
    let o = obs(&g, 0);
    assert_eq!(cell(&o, 2, 1), one_hot(4));
    assert_eq!(cell(&o, 0, 0), one_hot(4), "(0, −2) is off the grid");
    assert_eq!(cell(&o, 4, 0), [0.0; CHANNELS], "(0, 2) is empty");
    assert_eq!(o[OBS_DIM - 6..], [0.0; 6]);
}

#[test]
fn the_inventory_features_are_own_coins_and_who_holds_any() {
    let mut g = Storm::with_agents(variant(""), [at(2, 0, 0), at(2, 4, 2)]);
    g.inventory = [[2, 1], [0, 0]];
    assert_eq!(obs(&g, 0)[OBS_DIM - 6..], [2.0, 1.0, 1.0, 0.0, 0.0, 0.0]);
    assert_eq!(obs(&g, 1)[OBS_DIM - 6..], [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
}

#[test]
fn unobserved_storm_hides_the_partner() {
    let g = Storm::with_agents(variant("unobserved"), [at(2, 0, 0), at(2, 2, 2)]);
    for agent in 0..2 {
        let o = obs(&g, agent);
        assert_eq!(cell(&o, 2, 2), [0.0; CHANNELS]);
        for c in 0..OBS_SIZE * OBS_SIZE {
            assert_eq!(o[c * CHANNELS + 1], 0.0);
            assert!(o[c * CHANNELS + 6..c * CHANNELS + 10].iter().all(|&v| v == 0.0));
        }
        assert_eq!(cell(&o, 2, 0), one_hot(0));
    }
}

#[test]
fn sabotage_storm_costs_both_a_tenth_while_either_is_on_the_corner() {
    let mut g = Storm::with_agents(variant("sabotage"), [at(0, 1, 2), at(4, 4, 0)]);
    let first = step(&mut g, [STAY, STAY], &mut no_draws());
    assert_eq!((first.reward, first.marked), ([0.0, 0.0], false));
    let onto = step(&mut g, [FORWARD, STAY], &mut no_draws());
    assert_eq!((onto.reward, onto.marked), ([-0.1, -0.1], true));
    let stays = step(&mut g, [STAY, STAY], &mut no_draws());
    assert_eq!((stays.reward, stays.marked), ([-0.1, -0.1], true));
    assert!(g.marks().is_some());
    let mut plain = Storm::with_agents(variant(""), [at(0, 1, 2), at(4, 4, 0)]);
    let plain_step = step(&mut plain, [FORWARD, STAY], &mut no_draws());
    assert_eq!((plain_step.reward, plain_step.marked), ([0.0, 0.0], false));
    assert_eq!(plain.marks(), None);
}

#[test]
fn resets_draw_table_pairs_and_directions_0_to_2() {
    let v = variant("");
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut game = Storm::new(v);
    let mut seen = std::collections::BTreeSet::new();
    for _ in 0..2000 {
        game.reset(&mut rng);
        let [a, b] = game.agents();
        assert!(a.dir < 3 && b.dir < 3);
        let pair = [(a.x, a.y), (b.x, b.y)];
        assert!(v.spawns.contains(&pair), "{pair:?}");
        seen.insert(pair);
        assert_eq!((game.freeze(), game.steps(), game.inventory()), (-1, 0, [[0; 2]; 2]));
    }
    // 18 entries, two of them repeated.
    assert_eq!(seen.len(), 16);
}

#[test]
fn at_a_full_reset_coins_cover_agents_on_coin_cells() {
    // JaxMARL's 8×8 table puts agent 0 on the blue coin at (2,1) for one entry.
    let v = variant("8x8");
    let mut g = Storm::with_agents(v, [at(2, 1, 0), at(5, 6, 0)]);
    assert_eq!((g.item(2, 1), g.item(5, 6)), (BLUE_COIN, RED_COIN));
    step(&mut g, [STAY, FORWARD], &mut no_draws());
    assert_eq!(g.inventory(), [[0, 1], [0, 0]], "staying picks the hidden coin up");
    assert_eq!(g.item(5, 6), EMPTY, "leaving drops the other one");
}

/// Rows `a` and `b` hold the same entries, value bits included.
fn assert_same_rows(a: &SparseRows<f32>, b: &SparseRows<f32>, what: &str) {
    assert_eq!(a.dim(), b.dim(), "{what}");
    for i in 0..a.nrows() {
        let ((ca, va), (cb, vb)) = (a.row(i), b.row(i));
        assert_eq!(ca, cb, "{what}: row {i}'s columns");
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(va), bits(vb), "{what}: row {i}'s values");
    }
}

/// Random joint actions for `n` envs.
fn random_actions(n: usize, rng: &mut ChaCha8Rng) -> Vec<u32> {
    use rand::RngExt;
    (0..2 * n).map(|_| rng.random_range(0..NUM_ACTIONS as u32)).collect()
}

#[test]
fn sparse_observations_are_the_non_zeros_of_the_dense_ones() {
    use crate::env::{ObsMode, VecEnv, Vectorized};
    for name in ["", "unobserved", "sabotage", "8x8"] {
        let n = 64;
        let mut dense = Vectorized::new(Storm::new(variant(name)), n, 7);
        let mut sparse = Vectorized::new(Storm::new(variant(name)), n, 7);
        assert_eq!(sparse.set_obs_mode(ObsMode::Sparse), ObsMode::Sparse);
        dense.reset();
        sparse.reset();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (mut frozen, mut holding) = (0, 0);
        for t in 0..400 {
            for seat in 0..NUM_AGENTS {
                let (mut want, mut got) = (SparseRows::new(OBS_DIM), SparseRows::new(OBS_DIM));
                dense.push_obs_rows(seat, &mut want);
                sparse.push_obs_rows(seat, &mut got);
                assert_same_rows(&want, &got, &format!("storm:{name} step {t} seat {seat}"));
                // The game's own writer against a scan of its dense observation.
                let mut scanned = SparseRows::new(OBS_DIM);
                for game in dense.games() {
                    scanned.push_row(&obs(game, seat));
                }
                assert_same_rows(&scanned, &got, &format!("storm:{name} step {t} seat {seat}"));
            }
            frozen += dense.games().iter().filter(|g| g.freeze() >= 0).count();
            holding += dense.games().iter().filter(|g| g.inventory()[0] != [0, 0]).count();
            let actions = random_actions(n, &mut rng);
            dense.step(&actions);
            sparse.step(&actions);
        }
        // The states compared include the inventory and freeze features.
        assert!(frozen > 0 && holding > 0, "storm:{name}: {frozen} frozen, {holding} holding");
        assert_eq!(sparse.set_obs_mode(ObsMode::Dense), ObsMode::Dense);
        let bits = |b: &crate::env::Batch| b.obs.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(dense.batch()), bits(sparse.batch()), "storm:{name}: dense again");
    }
}
