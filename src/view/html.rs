//! The episode viewer: one self-contained HTML file (frames as PNG data URIs, the step
//! records as JSON, a few lines of script) with a step slider, play/pause, and each step's
//! actions, both players' probabilities and the rewards beside the picture. It opens from
//! the file system with no server; `#step=N` in the address opens it at step N.

use serde::Serialize;

use super::canvas::Canvas;
use super::encode::{base64, png};
use super::episode::{StepRecord, StepsFile};
use crate::env::NUM_AGENTS;

/// What the page's script reads as `DATA`. Fields are in name order, and numbers are the
/// f32 values widened exactly to f64 (the numbers JavaScript holds), so a page's bytes are a
/// function of the episode alone.
#[derive(Serialize)]
struct Data<'a> {
    action_names: &'a [String],
    agents: &'a [String; NUM_AGENTS],
    delay_ms: u32,
    frames: Vec<String>,
    steps: Vec<Step>,
}

/// One step as the script reads it ([`StepRecord`], fields in name order).
#[derive(Serialize)]
struct Step {
    actions: [usize; NUM_AGENTS],
    done: bool,
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    marked: bool,
    probs: [Option<Vec<f64>>; NUM_AGENTS],
    reward: [f64; NUM_AGENTS],
    shaped_reward: [f64; NUM_AGENTS],
    t: usize,
}

impl Step {
    fn of(r: &StepRecord) -> Self {
        let wide = |x: &[f32; NUM_AGENTS]| x.map(f64::from);
        Step {
            actions: r.actions,
            done: r.done,
            marked: r.marked,
            probs: r.probs.clone().map(|p| p.map(|p| p.into_iter().map(f64::from).collect())),
            reward: wide(&r.reward),
            shaped_reward: wide(&r.shaped_reward),
            t: r.t,
        }
    }
}

const STYLE: &str = "body{margin:0;font:14px sans-serif;background:#f6f4ee;color:#1c1c20}\
#pic{display:block;image-rendering:pixelated}\
#wrap{display:flex;gap:16px;align-items:flex-start}\
#side{padding:8px 12px;min-width:300px}\
#controls{padding:8px;display:flex;gap:8px;align-items:center}\
#slider{flex:1;min-width:160px}\
table{border-collapse:collapse;margin:4px 0 10px}td{padding:1px 6px}\
.bar{height:10px;background:#2c60dc}.chosen{font-weight:bold;background:#ffec60}\
h3{margin:6px 0}.seat0{color:#da3030}.seat1{color:#2c60dc}";

const SCRIPT: &str = r#"
const pic = document.getElementById('pic');
const slider = document.getElementById('slider');
const stepLabel = document.getElementById('step');
const info = document.getElementById('info');
const button = document.getElementById('play');
let timer = null;
function esc(s) { return String(s).replace(/[&<>]/g, c => ({'&': '&amp;', '<': '&lt;', '>': '&gt;'}[c])); }
function probTable(seat, rec) {
  const probs = rec.probs[seat];
  let html = '<h3 class="seat' + seat + '">seat ' + seat + ': ' + esc(DATA.agents[seat]) + '</h3>';
  html += '<div>action: <b id="action' + seat + '">' + esc(DATA.action_names[rec.actions[seat]]) + '</b></div>';
  if (!probs) { return html + '<div>(a person: no probabilities)</div>'; }
  html += '<table>';
  probs.forEach((p, a) => {
    if (p <= 0 && a !== rec.actions[seat]) return;
    const cls = a === rec.actions[seat] ? ' class="chosen"' : '';
    html += '<tr' + cls + '><td>' + esc(DATA.action_names[a]) + '</td><td>' + p.toFixed(3) +
      '</td><td><div class="bar" style="width:' + Math.round(p * 120) + 'px"></div></td></tr>';
  });
  return html + '</table>';
}
function show(t) {
  t = Math.max(0, Math.min(DATA.frames.length - 1, t | 0));
  pic.src = DATA.frames[t];
  stepLabel.textContent = String(t);
  let html = '';
  const ret = [0, 0];
  for (let k = 0; k < t; k++) { ret[0] += DATA.steps[k].reward[0]; ret[1] += DATA.steps[k].reward[1]; }
  if (t === 0) {
    html += '<div>the reset: no action yet</div>';
  } else {
    const rec = DATA.steps[t - 1];
    html += '<div>step ' + t + ': the actions taken in the state before, with their probabilities</div>';
    html += probTable(0, rec) + probTable(1, rec);
    html += '<div>reward: <b id="reward">' + rec.reward.join(' / ') + '</b>';
    if (rec.shaped_reward.some(x => x !== 0)) html += ' (shaped ' + rec.shaped_reward.join(' / ') + ')';
    html += (rec.done ? ' — episode over' : '') + '</div>';
  }
  html += '<div>return so far: <b id="return">' + ret.map(x => +x.toFixed(3)).join(' / ') + '</b></div>';
  info.innerHTML = html;
}
slider.addEventListener('input', () => show(+slider.value));
function stop() { if (timer) { clearInterval(timer); timer = null; } button.textContent = 'play'; }
button.addEventListener('click', () => {
  if (timer) { stop(); return; }
  if (+slider.value >= DATA.frames.length - 1) slider.value = 0;
  button.textContent = 'pause';
  timer = setInterval(() => {
    if (+slider.value >= DATA.frames.length - 1) { stop(); return; }
    slider.value = +slider.value + 1;
    slider.dispatchEvent(new Event('input'));
  }, DATA.delay_ms);
});
document.addEventListener('keydown', e => {
  const d = e.key === 'ArrowRight' ? 1 : e.key === 'ArrowLeft' ? -1 : 0;
  if (d) { slider.value = +slider.value + d; slider.dispatchEvent(new Event('input')); }
});
function fromHash() {
  const m = /step=(\d+)/.exec(location.hash);
  slider.value = m ? m[1] : 0;
  slider.dispatchEvent(new Event('input'));
}
window.addEventListener('hashchange', fromHash);
fromHash();
"#;

fn escape_html(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// The viewer page of an episode whose states are drawn as `frames` (steps + 1 of them),
/// advancing every `delay_ms` milliseconds when playing.
///
/// # Errors
/// When a frame cannot be encoded.
pub fn page(
    title: &str,
    steps: &StepsFile,
    frames: &[Canvas],
    delay_ms: u32,
) -> Result<String, String> {
    let uris = frames
        .iter()
        .map(|f| png(f).map(|bytes| format!("data:image/png;base64,{}", base64(&bytes))))
        .collect::<Result<Vec<_>, _>>()?;
    let data = Data {
        action_names: &steps.action_names,
        agents: &steps.agents,
        delay_ms,
        frames: uris,
        steps: steps.steps.iter().map(Step::of).collect(),
    };
    // `<` appears in JSON only inside strings, where `\u003c` means the same: with no raw `<`
    // left, neither `</script>` nor `<!--` (which would hide the closing tag) can occur.
    let json = serde_json::to_string(&data).map_err(|e| e.to_string())?.replace('<', "\\u003c");
    let last = frames.len().saturating_sub(1);
    let title = escape_html(title);
    Ok(format!(
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>{title}</title>\
         <style>{STYLE}</style></head><body>\n<div id=\"wrap\"><div><img id=\"pic\" alt=\"the game\">\
         <div id=\"controls\"><button id=\"play\">play</button>\
         <input type=\"range\" id=\"slider\" min=\"0\" max=\"{last}\" value=\"0\">\
         <span>step <b id=\"step\">0</b> / {last}</span></div></div>\n<div id=\"side\"><h3>{title}</h3>\
         <div>returns: {r0} / {r1}</div><div id=\"info\"></div></div></div>\n\
         <script>const DATA = {json};\n{SCRIPT}</script></body></html>\n",
        r0 = steps.returns[0],
        r1 = steps.returns[1],
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Any name a run dir may have (the agents are named by it) stays data: the page's only
    /// `<script` and `</script>` are its own, and the JSON reads back to the same names.
    #[test]
    fn names_with_markup_cannot_end_or_hide_the_script_block() {
        let hostile = "<!--<script>x</script>";
        let steps = StepsFile {
            env: "matrix:demo".into(),
            agents: [hostile.into(), "</script><b>".into()],
            action_names: vec!["<a>".into()],
            returns: [0.0, 0.0],
            steps: Vec::new(),
        };
        let frames = vec![Canvas::new(2, 2, 0)];
        let html = page("t", &steps, &frames, 100).unwrap();
        assert_eq!(html.matches("<script").count(), 1, "{html}");
        assert_eq!(html.matches("</script>").count(), 1, "{html}");
        assert!(!html.contains("<!--"), "{html}");
        let start = html.find("const DATA = ").unwrap() + "const DATA = ".len();
        let end = start + html[start..].find(";\n").unwrap();
        let data: serde_json::Value = serde_json::from_str(&html[start..end]).unwrap();
        assert_eq!(data["agents"][0], hostile);
        assert_eq!(data["action_names"][0], "<a>");
    }
}
