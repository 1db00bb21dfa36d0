//! The feature frontend, chosen by configuration: KLT (FAST corners followed by pyramidal
//! Lucas–Kanade) or ORB (oriented FAST + rotated BRIEF, matched by Hamming distance). The
//! pipeline talks to [`Features`] only, so the choice lives here and nowhere else; everything
//! after the frontend (geometry, map, bundle adjustment, scale) works on the tracks alike.

use crate::fast::{Corner, FastParams, Grid, detect_in_free_cells};
use crate::klt::{KltParams, track};
use crate::orb::{Descriptor, OrbExtractor, OrbParams, TrackQuery};
use crate::pyramid::Pyramid;

/// Which frontend makes and follows the tracks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Frontend {
    /// FAST + pyramidal KLT: sub-pixel, fast; the default.
    #[default]
    Klt,
    /// ORB descriptors matched frame to frame: survives larger motion and blur-free
    /// appearance changes that LK's brightness constancy does not, at integer-pixel accuracy.
    Orb,
}

impl Frontend {
    pub fn name(self) -> &'static str {
        match self {
            Frontend::Klt => "klt",
            Frontend::Orb => "orb",
        }
    }
}

/// The frontend in use, with its per-frame state.
pub(crate) enum Features {
    Klt,
    Orb {
        orb: Box<OrbExtractor>,
        /// Matched keypoint per track, and new-track keypoints (scratch).
        matches: Vec<Option<u32>>,
        picks: Vec<u32>,
    },
}

impl Features {
    pub fn new(kind: Frontend, params: OrbParams) -> Self {
        match kind {
            Frontend::Klt => Features::Klt,
            Frontend::Orb => Features::Orb {
                orb: Box::new(OrbExtractor::new(params)),
                matches: Vec::new(),
                picks: Vec::new(),
            },
        }
    }

    /// Once per frame, after `cur` is built: ORB extracts the frame's keypoints here, for both
    /// the matching and the new tracks of this frame.
    pub fn begin_frame(&mut self, cur: &Pyramid) {
        if let Features::Orb { orb, .. } = self {
            orb.extract(cur.level(0));
        }
    }

    /// Follows the tracks from `prev` into `cur`. `pts`, `queries`: per track, its pixel and
    /// what ORB matching needs (the prediction, descriptor, freshness). Fills `out` with each
    /// track's new pixel (or `None`) and `out_desc` with its new descriptor (ORB only).
    #[allow(clippy::too_many_arguments)]
    pub fn track(
        &mut self,
        prev: &Pyramid,
        cur: &Pyramid,
        pts: &[[f32; 2]],
        guesses: &[[f32; 2]],
        queries: &[TrackQuery],
        klt: &KltParams,
        out: &mut Vec<Option<[f32; 2]>>,
        out_desc: &mut Vec<Descriptor>,
    ) {
        out_desc.clear();
        match self {
            Features::Klt => {
                track(prev, cur, pts, guesses, klt, out);
                out_desc.resize(out.len(), [0; 4]);
            }
            Features::Orb { orb, matches, .. } => {
                orb.match_tracks(queries, matches);
                out.clear();
                for m in matches.iter() {
                    let k = m.map(|k| k as usize);
                    out.push(k.map(|k| orb.keypoints.px[k]));
                    out_desc.push(k.map_or([0; 4], |k| orb.keypoints.desc[k]));
                }
            }
        }
    }

    /// Appends new features in the free cells of `grid` (at most `max_new`, strongest first)
    /// to `corners`, with their descriptors (zero for KLT) in `descs`.
    pub fn detect(
        &mut self,
        cur: &Pyramid,
        grid: &mut Grid,
        fast: &FastParams,
        max_new: usize,
        corners: &mut Vec<Corner>,
        descs: &mut Vec<Descriptor>,
    ) {
        descs.clear();
        match self {
            Features::Klt => {
                detect_in_free_cells(cur.level(0), grid, fast, max_new, corners);
                descs.resize(corners.len(), [0; 4]);
            }
            Features::Orb { orb, picks, .. } => {
                picks.clear();
                orb.new_in_free_cells(grid, max_new, picks);
                for &k in picks.iter() {
                    let k = k as usize;
                    let [x, y] = orb.keypoints.px[k];
                    corners.push(Corner {
                        x,
                        y,
                        score: orb.keypoints.score[k],
                    });
                    descs.push(orb.keypoints.desc[k]);
                }
            }
        }
    }
}
