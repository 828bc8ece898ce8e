//! The report's figures drawn from its data ([`super::model::Drawing`]): each image as SVG
//! and PNG under `figures/`, each evaluation's chosen episodes as GIFs under `figures/NAME/`.
//! Drawing decides nothing: every value and label drawn was computed before.

use std::path::Path;

use super::super::figures;
use super::super::StudyError;
use super::model::Drawing;

/// Draw every figure of `drawings` under `out/figures/`; the folder is made only when there
/// is something to draw.
///
/// # Errors
/// A figure cannot be written; the error names it.
pub(crate) fn figures(out: &Path, drawings: &[Drawing]) -> Result<(), StudyError> {
    let dir = out.join("figures");
    for d in drawings {
        std::fs::create_dir_all(&dir).map_err(|e| StudyError::io(&dir, e))?;
        let name = match d {
            Drawing::Episodes(played) => {
                played.write_gifs(&dir.join(&played.name))?;
                continue;
            }
            Drawing::Curves { name, .. }
            | Drawing::Heatmap { name, .. }
            | Drawing::Bars { name, .. }
            | Drawing::Influence { name, .. } => name,
        };
        for ext in ["svg", "png"] {
            let path = dir.join(format!("{name}.{ext}"));
            let drawn = match d {
                Drawing::Curves { lines, .. } => figures::curves(&path, lines),
                Drawing::Heatmap { eval, grid, .. } => figures::heatmap(&path, eval, grid),
                Drawing::Bars { eval, stats, .. } => figures::bars(&path, eval, stats),
                Drawing::Influence { group, steps, .. } => figures::influence(&path, group, steps),
                Drawing::Episodes(_) => Ok(()),
            };
            drawn.map_err(|err| StudyError::io(&path, err))?;
        }
    }
    Ok(())
}
