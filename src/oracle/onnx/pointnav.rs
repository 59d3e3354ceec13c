//! A PointNav policy export (`--pointnav onnx:PATH`), e.g. VER as the paper uses it, behind
//! the [`PointNavPolicy`] trait.
//!
//! Signature: inputs `depth` float32 [1, H, W, 1] (normalised to [0, 1] between
//! `min_depth` and `max_depth`), `pointgoal` float32 [1, 2] (ρ metres, θ radians, positive
//! left), `rnn_hidden` float32 [1, L, D], `prev_action` int64 [1, 1] (Habitat's index),
//! `mask` float32 [1, 1] (0 right after a reset, else 1); outputs `logits` float32 [1, 4]
//! (stop, move_forward, turn_left, turn_right) and `rnn_hidden_out` [1, L, D]. The action
//! is the arg-max (deterministic, as VLFM runs VER).
//!
//! Depth preprocessing: nearest-neighbour resampling to H×W at pixel centres (depth must
//! not be blended across an edge), clipping, normalisation; a hole (0) stays 0.

use crate::oracle::frame::Frame;
use crate::oracle::onnx::{failure, input_shape, load};
use crate::oracle::pointnav::{argmax_action, PointNavAnswer, PointNavPolicy, PointNavRequest, HABITAT_ACTIONS};
use crate::oracle::OracleError;
use crate::task::action::Action;
use std::path::Path;

/// The policy's depth input: `h`×`w` nearest samples of the frame, clipped to
/// `[min, max]` and mapped to [0, 1]; holes stay 0.
pub fn depth_tensor(f: &Frame, h: usize, w: usize, min: f32, max: f32) -> Vec<f32> {
    let (fw, fh) = (f.width as usize, f.height as usize);
    let cols: Vec<usize> = (0..w).map(|x| ((x * 2 + 1) * fw / (2 * w)).min(fw - 1)).collect();
    let mut t = Vec::with_capacity(h * w);
    for y in 0..h {
        let row = ((y * 2 + 1) * fh / (2 * h)).min(fh - 1) * fw;
        for &c in &cols {
            let d = f.depth[row + c];
            t.push(if d > 0.0 { (d.clamp(min, max) - min) / (max - min) } else { 0.0 });
        }
    }
    t
}

fn habitat_index(a: Action) -> i64 {
    HABITAT_ACTIONS.iter().position(|&x| x == a).unwrap_or(0) as i64
}

pub struct OnnxPointNav {
    session: ort::session::Session,
    id: String,
    depth_hw: (usize, usize),
    hidden_shape: [usize; 3],
    pub min_depth: f32,
    pub max_depth: f32,
}

impl OnnxPointNav {
    pub fn load(path: &Path) -> Result<Self, OracleError> {
        let m = load("pointnav", path)?;
        let d = input_shape(&m, "depth", "pointnav", path)?;
        let depth_hw = match d[..] {
            [_, h, w, 1] if h > 0 && w > 0 => (h as usize, w as usize),
            _ => return Err(failure("pointnav", path, format!("input `depth` is {d:?}, not [1, H, W, 1]"))),
        };
        let hs = input_shape(&m, "rnn_hidden", "pointnav", path)?;
        let hidden_shape = match hs[..] {
            [_, l, d] if l > 0 && d > 0 => [1, l as usize, d as usize],
            _ => return Err(failure("pointnav", path, format!("input `rnn_hidden` is {hs:?}, not [1, L, D]"))),
        };
        for name in ["pointgoal", "prev_action", "mask"] {
            input_shape(&m, name, "pointnav", path)?;
        }
        for name in ["logits", "rnn_hidden_out"] {
            if !m.session.outputs().iter().any(|o| o.name() == name) {
                return Err(failure("pointnav", path, format!("the model has no output `{name}`")));
            }
        }
        Ok(OnnxPointNav {
            session: m.session,
            id: format!("onnx-pointnav/{}", m.sha16),
            depth_hw,
            hidden_shape,
            min_depth: 0.5,
            max_depth: 5.0,
        })
    }
}

impl PointNavPolicy for OnnxPointNav {
    fn id(&self) -> &str {
        &self.id
    }

    fn act(&mut self, req: &PointNavRequest<'_>) -> Result<PointNavAnswer, OracleError> {
        let id = self.id.clone();
        let fail = |m: String| OracleError::Failed { oracle: id.clone(), message: m };
        let (h, w) = self.depth_hw;
        let n = self.hidden_shape.iter().product::<usize>();
        let hidden = match req.hidden.len() {
            0 => vec![0.0f32; n],
            k if k == n => req.hidden.to_vec(),
            k => return Err(fail(format!("recurrent state of {k} values, the model takes {n}"))),
        };
        let t = |e: ort::Error| fail(e.to_string());
        let inputs = ort::inputs![
            "depth" => ort::value::Tensor::from_array(([1usize, h, w, 1], depth_tensor(req.frame, h, w, self.min_depth, self.max_depth))).map_err(t)?,
            "pointgoal" => ort::value::Tensor::from_array(([1usize, 2], vec![req.rho, req.theta])).map_err(t)?,
            "rnn_hidden" => ort::value::Tensor::from_array((self.hidden_shape, hidden)).map_err(t)?,
            "prev_action" => ort::value::Tensor::from_array(([1usize, 1], vec![habitat_index(req.prev_action)])).map_err(t)?,
            "mask" => ort::value::Tensor::from_array(([1usize, 1], vec![req.not_done as u8 as f32])).map_err(t)?,
        ];
        let out = self.session.run(inputs).map_err(t)?;
        let (_, logits) = out["logits"].try_extract_tensor::<f32>().map_err(t)?;
        let (_, next) = out["rnn_hidden_out"].try_extract_tensor::<f32>().map_err(t)?;
        let action = argmax_action(logits).ok_or_else(|| fail(format!("output `logits` is not 4 numbers: {logits:?}")))?;
        if next.len() != n {
            return Err(fail(format!("output `rnn_hidden_out` has {} values, not {n}", next.len())));
        }
        Ok(PointNavAnswer { action, logits: logits.to_vec(), hidden: next.to_vec() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_is_sampled_clipped_and_normalised() {
        let mut f = Frame::blank(4, 2);
        f.depth = vec![0.2, 1.0, 2.75, 9.0, 0.0, 5.0, 0.5, 3.0];
        // 2×2 samples the pixel centres (1, 0), (3, 0), (1, 1), (3, 1).
        let t = depth_tensor(&f, 2, 2, 0.5, 5.0);
        assert_eq!(t, vec![(1.0 - 0.5) / 4.5, 1.0, 1.0, (3.0 - 0.5) / 4.5]);
        // Same size: identity sampling; below min clips to 0, a hole stays 0.
        let t = depth_tensor(&f, 2, 4, 0.5, 5.0);
        assert_eq!(t[0], 0.0);
        assert_eq!(t[4], 0.0);
        assert_eq!(t[2], 0.5);
        assert_eq!(habitat_index(Action::TurnRight), 3);
    }
}
