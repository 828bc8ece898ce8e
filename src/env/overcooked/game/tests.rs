//! Tests of the Overcooked rules, observation and state snapshots in [`super`].

use rand::SeedableRng;

use super::super::layout::by_name;
use super::*;

const UP: usize = 0;
const DOWN: usize = 1;
const RIGHT: usize = 2;
const LEFT: usize = 3;
const STAY: usize = ACTION_STAY;
const ACT: usize = ACTION_INTERACT;

fn kitchen(name: &str, dirs: [u8; 2]) -> Overcooked {
    Overcooked::new(by_name(name).unwrap(), dirs)
}

fn rng() -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(0)
}

fn play(game: &mut Overcooked, script: &[[usize; 2]]) -> Vec<StepOutcome> {
    let mut r = rng();
    script.iter().map(|&a| game.step(a, &mut r)).collect()
}

fn obs(game: &Overcooked, agent: usize) -> Vec<f32> {
    let mut out = vec![f32::NAN; game.spec().obs_dim];
    game.write_obs(agent, &mut out);
    out
}

fn channel(game: &Overcooked, agent: usize, x: usize, y: usize, ch: usize) -> f32 {
    obs(game, agent)[(y * game.layout().width + x) * OBS_CHANNELS + ch]
}

// cramped_room:
//   WWPWW      pot (2,0); onion piles (0,1), (4,1); plates (1,3); goal (3,3)
//   O0 1O      agent 0 at (1,1), agent 1 at (3,1)
//   W   W
//   WBWXW

#[test]
fn a_blocked_move_still_turns() {
    let mut g = kitchen("cramped_room", [1, 1]);
    play(&mut g, &[[UP, RIGHT]]);
    assert_eq!(g.pos, [6, 8], "a counter and an onion pile block");
    assert_eq!(g.dir, [0, 2]);
}

#[test]
fn moves_go_to_free_floor() {
    let mut g = kitchen("cramped_room", [0, 0]);
    play(&mut g, &[[DOWN, DOWN], [RIGHT, STAY]]);
    assert_eq!(g.pos, [12, 13]);
    assert_eq!(g.dir, [2, 1]);
}

#[test]
fn stay_and_interact_keep_position_and_facing() {
    let mut g = kitchen("cramped_room", [3, 2]);
    play(&mut g, &[[STAY, ACT]]);
    assert_eq!((g.pos, g.dir), ([6, 8], [3, 2]));
}

#[test]
fn agents_targeting_one_cell_both_stay() {
    let mut g = kitchen("cramped_room", [0, 0]);
    play(&mut g, &[[RIGHT, LEFT]]);
    assert_eq!(g.pos, [6, 8]);
    assert_eq!(g.dir, [2, 3]);
    // Moving into a cell the other agent keeps is the same collision.
    play(&mut g, &[[RIGHT, STAY], [RIGHT, STAY]]);
    assert_eq!(g.pos, [7, 8]);
}

#[test]
fn agents_cannot_swap_but_can_follow() {
    let mut g = kitchen("cramped_room", [0, 0]);
    play(&mut g, &[[RIGHT, STAY]]);
    assert_eq!(g.pos, [7, 8]);
    play(&mut g, &[[RIGHT, LEFT]]);
    assert_eq!(g.pos, [7, 8], "a swap is refused");
    play(&mut g, &[[RIGHT, DOWN]]);
    assert_eq!(g.pos, [8, 13], "agent 0 steps into the cell agent 1 leaves");
}

#[test]
fn onions_go_into_the_pot_and_three_start_cooking() {
    let mut g = kitchen("cramped_room", [3, 0]);
    // Agent 0 takes an onion from the pile on its left, walks under the pot, drops it in.
    let out = play(&mut g, &[[ACT, STAY]]);
    assert_eq!((g.hand[0], out[0].shaped_reward), (Item::Onion, [0.0, 0.0]));
    let out = play(&mut g, &[[RIGHT, STAY], [UP, STAY], [ACT, STAY]]);
    assert_eq!(g.pos[0], 7);
    assert_eq!(out[2].shaped_reward, [PLACEMENT_IN_POT_REWARD, 0.0]);
    assert_eq!((g.hand[0], g.pot_status[0]), (Item::Nothing, 22));
    assert_eq!(channel(&g, 1, 2, 0, CH_ONIONS_IN_POT), 1.0);
    // Two more onions: the third starts the 20-step cook, already one step in.
    for _ in 0..2 {
        play(&mut g, &[[LEFT, STAY], [ACT, STAY], [RIGHT, STAY], [UP, STAY], [ACT, STAY]]);
    }
    assert_eq!(g.pot_status[0], 19);
    assert_eq!(channel(&g, 0, 2, 0, CH_ONIONS_IN_POT), 0.0);
    assert_eq!(channel(&g, 0, 2, 0, CH_ONIONS_IN_SOUP), 3.0);
    assert_eq!(channel(&g, 0, 2, 0, CH_COOK_TIME), 19.0);
    // A fourth onion is refused while cooking.
    play(&mut g, &[[LEFT, STAY], [ACT, STAY], [RIGHT, STAY], [UP, STAY]]);
    let out = play(&mut g, &[[ACT, STAY]]);
    assert_eq!((g.hand[0], out[0].shaped_reward[0]), (Item::Onion, 0.0));
    assert_eq!(g.pot_status[0], 14);
    play(&mut g, &vec![[STAY, STAY]; 14]);
    assert_eq!(g.pot_status[0], POT_READY);
    assert_eq!(channel(&g, 0, 2, 0, CH_SOUP_READY), 1.0);
    assert_eq!(channel(&g, 0, 2, 0, CH_COOK_TIME), 0.0);
}

fn ready_soup_kitchen() -> Overcooked {
    let mut g = kitchen("cramped_room", [0, 0]);
    g.pot_status[0] = POT_READY;
    g
}

#[test]
fn a_plate_takes_a_ready_soup_and_the_goal_pays_both() {
    let mut g = ready_soup_kitchen();
    // Agent 0 walks to (1,2), faces the plate pile below, takes a plate (useful: the
    // pot is busy and nobody holds a plate).
    let out = play(&mut g, &[[DOWN, STAY], [DOWN, STAY], [ACT, STAY]]);
    assert_eq!(g.hand[0], Item::Plate);
    assert_eq!(out[2].shaped_reward, [PLATE_PICKUP_REWARD, 0.0]);
    assert_eq!(channel(&g, 0, 1, 2, CH_PLATE), 1.0, "a held plate shows at its holder");
    let out = play(&mut g, &[[UP, STAY], [RIGHT, STAY], [UP, STAY], [ACT, STAY]]);
    assert_eq!((g.hand[0], g.pot_status[0]), (Item::Dish, POT_EMPTY));
    assert_eq!(out[3].shaped_reward, [SOUP_PICKUP_REWARD, 0.0]);
    assert_eq!(channel(&g, 1, 2, 1, CH_SOUP_READY), 1.0);
    assert_eq!(channel(&g, 1, 2, 1, CH_ONIONS_IN_SOUP), 3.0);
    // Agent 0 goes to (3,2) and delivers down into the goal.
    let out = play(&mut g, &[[DOWN, STAY], [RIGHT, STAY], [DOWN, STAY], [ACT, STAY]]);
    assert_eq!(g.pos[0], 13);
    assert_eq!(out[3].reward, [DELIVERY_REWARD, DELIVERY_REWARD]);
    assert_eq!(out[3].shaped_reward, [0.0, 0.0]);
    assert_eq!(g.hand[0], Item::Nothing);
}

#[test]
fn a_plate_is_rewarded_only_when_useful() {
    // Empty pot: no plate reward.
    let mut g = kitchen("cramped_room", [0, 0]);
    let out = play(&mut g, &[[DOWN, STAY], [DOWN, STAY], [ACT, STAY]]);
    assert_eq!((g.hand[0], out[2].shaped_reward[0]), (Item::Plate, 0.0));
    // One busy pot, the other agent already holds a plate: no reward.
    let mut g = ready_soup_kitchen();
    g.hand[1] = Item::Plate;
    let out = play(&mut g, &[[DOWN, STAY], [DOWN, STAY], [ACT, STAY]]);
    assert_eq!(out[2].shaped_reward[0], 0.0);
    // A plate lying on a counter: no reward.
    let mut g = ready_soup_kitchen();
    g.set_counter_item(10, Item::Plate);
    let out = play(&mut g, &[[DOWN, STAY], [DOWN, STAY], [ACT, STAY]]);
    assert_eq!((g.hand[0], out[2].shaped_reward[0]), (Item::Plate, 0.0));
}

#[test]
fn the_second_agent_sees_the_first_agents_new_plate() {
    // asymm_advantages: plate piles at (3,4) and (5,4), floor above both. With one busy
    // pot, the agent that goes first (agent 0) earns the plate reward; agent 1 then
    // counts agent 0's new plate and earns nothing.
    let mut g = kitchen("asymm_advantages", [1, 1]);
    g.pos = [30, 32];
    g.pot_status[0] = 10;
    let out = play(&mut g, &[[ACT, ACT]]);
    assert_eq!(g.hand, [Item::Plate, Item::Plate]);
    assert_eq!(out[0].shaped_reward, [PLATE_PICKUP_REWARD, 0.0]);
    // Alone, agent 1 would have earned it.
    let mut g = kitchen("asymm_advantages", [1, 1]);
    g.pos = [30, 32];
    g.pot_status[0] = 10;
    let out = play(&mut g, &[[STAY, ACT]]);
    assert_eq!(out[0].shaped_reward, [0.0, PLATE_PICKUP_REWARD]);
}

#[test]
fn agent_0_interacts_first_on_a_shared_counter() {
    // counter_circuit: the counter (2,2) has floor above, (2,1), and below, (2,3).
    let facing_the_middle = |hands: [Item; 2]| {
        let mut g = kitchen("counter_circuit", [1, 0]);
        g.pos = [10, 26];
        g.hand = hands;
        play(&mut g, &[[ACT, ACT]]);
        (g.hand, g.counter_item(18))
    };
    // Agent 0 drops, then agent 1 finds the onion and takes it.
    assert_eq!(
        facing_the_middle([Item::Onion, Item::Nothing]),
        ([Item::Nothing, Item::Onion], Item::Nothing)
    );
    // Agent 0 finds the counter bare, then agent 1 drops.
    assert_eq!(
        facing_the_middle([Item::Nothing, Item::Dish]),
        ([Item::Nothing, Item::Nothing], Item::Dish)
    );
}

#[test]
fn a_soup_on_a_counter_shows_as_a_ready_three_onion_soup() {
    let mut g = kitchen("counter_circuit", [1, 0]);
    g.pos = [10, 26];
    g.hand = [Item::Dish, Item::Nothing];
    play(&mut g, &[[ACT, STAY]]);
    let at = |ch: usize| channel(&g, 1, 2, 2, ch);
    assert_eq!((at(CH_SOUP_READY), at(CH_ONIONS_IN_SOUP), at(CH_COUNTER)), (1.0, 3.0, 0.0));
    assert_eq!((at(CH_PLATE), at(CH_ONION), at(CH_COOK_TIME)), (0.0, 0.0, 0.0));
}

#[test]
fn pots_and_goals_block_like_counters() {
    // cramped_room: agent 0 at (2,1) under the pot; agent 1 at (3,2) above the goal.
    let mut g = kitchen("cramped_room", [1, 0]);
    g.pos = [7, 13];
    play(&mut g, &[[UP, DOWN]]);
    assert_eq!((g.pos, g.dir), ([7, 13], [0, 1]));
}

#[test]
fn counters_take_and_give_one_item() {
    let mut g = kitchen("cramped_room", [3, 0]);
    play(&mut g, &[[ACT, STAY], [DOWN, STAY], [LEFT, STAY], [ACT, STAY]]);
    assert_eq!((g.hand[0], g.counter_item(10)), (Item::Nothing, Item::Onion));
    assert_eq!(channel(&g, 0, 0, 2, CH_ONION), 1.0);
    assert_eq!(channel(&g, 0, 0, 2, CH_COUNTER), 0.0);
    // Full counter refuses a second item; an empty hand picks the onion back up.
    g.hand[0] = Item::Plate;
    play(&mut g, &[[ACT, STAY]]);
    assert_eq!((g.hand[0], g.counter_item(10)), (Item::Plate, Item::Onion));
    g.hand[0] = Item::Nothing;
    let out = play(&mut g, &[[ACT, STAY]]);
    assert_eq!((g.hand[0], g.counter_item(10)), (Item::Onion, Item::Nothing));
    assert_eq!(out[0].shaped_reward, [0.0, 0.0]);
    assert_eq!(channel(&g, 0, 0, 2, CH_COUNTER), 1.0);
}

#[test]
fn piles_give_only_to_empty_hands_and_goal_takes_only_soup() {
    let mut g = kitchen("cramped_room", [3, 2]);
    g.hand = [Item::Plate, Item::Onion];
    let out = play(&mut g, &[[ACT, ACT]]);
    assert_eq!(g.hand, [Item::Plate, Item::Onion]);
    assert_eq!(out[0], StepOutcome::default());
    let mut g = kitchen("cramped_room", [1, 1]);
    g.pos = [11, 13];
    g.hand = [Item::Nothing, Item::Onion];
    let out = play(&mut g, &[[STAY, ACT]]);
    assert_eq!((g.hand[1], out[0].reward), (Item::Onion, [0.0, 0.0]));
}

#[test]
fn both_deliveries_in_one_step_pay_forty() {
    let mut g = kitchen("asymm_advantages", [0, 0]);
    // asymm_advantages: goals at (3,1) and (8,1); stand at (3,2) facing up and at (7,1)
    // facing right.
    g.pos = [21, 16];
    g.dir = [0, 2];
    g.hand = [Item::Dish, Item::Dish];
    let out = play(&mut g, &[[ACT, ACT]]);
    assert_eq!(out[0].reward, [40.0, 40.0]);
}

#[test]
fn episodes_last_400_steps_and_urgency_lights_the_last_40() {
    let mut g = kitchen("coord_ring", [0, 0]);
    let out = play(&mut g, &vec![[STAY, STAY]; 360]);
    assert!(out.iter().all(|o| !o.done));
    assert_eq!(channel(&g, 0, 0, 0, CH_URGENCY), 0.0);
    let out = play(&mut g, &[[STAY, STAY]]);
    assert!(!out[0].done);
    assert!(obs(&g, 1).chunks(OBS_CHANNELS).all(|cell| cell[CH_URGENCY] == 1.0));
    let out = play(&mut g, &vec![[STAY, STAY]; 39]);
    assert_eq!(out.iter().filter(|o| o.done).count(), 1);
    assert!(out[38].done);
}

#[test]
fn each_agent_sees_itself_first() {
    let g = kitchen("cramped_room", [2, 3]);
    let (a, b) = (obs(&g, 0), obs(&g, 1));
    let at = |x: usize, y: usize, c: usize| (y * 5 + x) * OBS_CHANNELS + c;
    assert_eq!((a[at(1, 1, 0)], a[at(3, 1, 1)]), (1.0, 1.0));
    assert_eq!((b[at(3, 1, 0)], b[at(1, 1, 1)]), (1.0, 1.0));
    assert_eq!((a[at(1, 1, 2 + 2)], a[at(3, 1, 6 + 3)]), (1.0, 1.0));
    assert_eq!((b[at(3, 1, 2 + 3)], b[at(1, 1, 6 + 2)]), (1.0, 1.0));
    // Static layers: cramped_room has counters at 0, 1, 3, 4, 10, 14, 15, 17, 19, a pot,
    // two onion piles, a plate pile and a goal.
    let count = |v: &[f32], c: usize| v.chunks(OBS_CHANNELS).filter(|cell| cell[c] == 1.0).count();
    assert_eq!(count(&a, CH_COUNTER), 9);
    assert_eq!(count(&a, CH_POT), 1);
    assert_eq!(count(&a, CH_ONION_PILE), 2);
    assert_eq!(count(&a, CH_PLATE_PILE), 1);
    assert_eq!(count(&a, CH_GOAL), 1);
    assert_eq!(a.iter().filter(|&&v| v != 0.0).count(), 2 + 2 + 9 + 1 + 2 + 1 + 1);
}

#[test]
fn reset_draws_facings_and_clears_the_kitchen() {
    let mut g = ready_soup_kitchen();
    g.hand = [Item::Dish, Item::Onion];
    g.step = 77;
    let mut r = rng();
    let mut seen = [[false; 4]; 2];
    for _ in 0..64 {
        g.reset(&mut r);
        assert_eq!((g.step, g.hand, g.pot_status[0]), (0, [Item::Nothing; 2], POT_EMPTY));
        assert_eq!(g.pos, [6, 8]);
        seen[0][usize::from(g.dir[0])] = true;
        seen[1][usize::from(g.dir[1])] = true;
    }
    assert_eq!(seen, [[true; 4]; 2]);
}

#[test]
fn a_step_is_marked_when_a_cook_stands_next_to_the_plates() {
    // cramped_room's plates are at (1,3): the floor cell (1,2) is next to them, the start
    // cells (1,1) and (3,1) are not, and (3,2) is next to the goal only.
    let mut game = kitchen("cramped_room", [0, 0]);
    assert!(game.marks().is_some());
    let marked: Vec<bool> =
        play(&mut game, &[[STAY, STAY], [STAY, DOWN], [DOWN, STAY], [UP, STAY]])
            .iter()
            .map(|o| o.marked)
            .collect();
    assert_eq!(marked, [false, false, true, false]);
}
