//! Typed views of the rollout buffers' two layouts, so every offset into them is computed
//! here: sample-major rows (`[T][B][seat][k]`, also the env batch's `[B][seat][k]`) and
//! seat-major scalars (`[seat][T][B]`, `[seat][T+1][B]`).

use std::ops::Range;

use crate::env::NUM_AGENTS;

/// `[i][seat][width]`: `width` values per seat of each sample `i` (`i = t·B + b`, or `b`
/// in an env batch). Feature rows, legal masks and actions (`width` 1) are laid out so.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Interleaved {
    /// Values per seat of one sample.
    pub width: usize,
}

impl Interleaved {
    /// The values of `seat` at sample `i` (seat first, as in `SeatMajor::at`).
    pub fn at(self, seat: usize, i: usize) -> Range<usize> {
        let o = (i * NUM_AGENTS + seat) * self.width;
        o..o + self.width
    }

    /// Both seats' values of samples `rows` (a run of whole samples).
    pub(crate) fn samples(self, rows: Range<usize>) -> Range<usize> {
        let per = NUM_AGENTS * self.width;
        rows.start * per..rows.end * per
    }

    /// Values held by `samples` samples.
    pub(crate) fn len(self, samples: usize) -> usize {
        samples * NUM_AGENTS * self.width
    }
}

/// `[seat][len]`: one block of `len` scalars per seat (`len = T·B` for rewards, advantages
/// and returns, `(T+1)·B` for values, whose last `B` are the bootstrap row).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct SeatMajor {
    /// Scalars per seat.
    pub len: usize,
}

impl SeatMajor {
    /// `seat`'s block.
    pub(crate) fn seat(self, seat: usize) -> Range<usize> {
        seat * self.len..(seat + 1) * self.len
    }

    /// Offset of `seat`'s scalar `i`.
    pub(crate) fn at(self, seat: usize, i: usize) -> usize {
        seat * self.len + i
    }

    /// Scalars held by both seats.
    pub(crate) fn total(self) -> usize {
        NUM_AGENTS * self.len
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offsets_follow_the_documented_layouts() {
        let rows = Interleaved { width: 3 };
        // Sample 2, seat 1: past 2 samples of 2 seats × 3 values, then seat 0's 3.
        assert_eq!(rows.at(1, 2), 15..18);
        assert_eq!(rows.samples(1..3), 6..18);
        assert_eq!(rows.len(4), 24);
        let per_seat = SeatMajor { len: 10 };
        assert_eq!((per_seat.seat(1), per_seat.at(1, 4), per_seat.total()), (10..20, 14, 20));
    }
}
