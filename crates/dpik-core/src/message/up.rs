//! Child → parent: the downstream cost as a function of the parent's twist.

use super::status::{DecodeError, Status};
pub use crate::cost::Cost;
use crate::factor::Factor;
use crate::levels::MAX_LEVELS;
use crate::quadratic::{Form, Quadratic};

/// The **up** message (ALGORITHM.md §5): tick number, status, and the cost of
/// everything downstream of the sender as a function of its parent body's
/// spatial twist (angular-first), one per priority level (§10; a network
/// uses the first `L` of [`MAX_LEVELS`]). On the wire a message of `L`
/// levels takes [`Up::wire_size`]`(L)` bytes: 264 for one level, 240 more
/// per level.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(C)]
pub struct Up {
    /// The tick this message belongs to.
    pub tick: u64,
    /// Flags and fault.
    pub status: Status,
    /// The downstream cost of each level, highest first, in the network's
    /// form.
    pub cost: [Cost; MAX_LEVELS],
}

/// The words of an up message of up to [`MAX_LEVELS`] levels, as a transport
/// carries them: a message of `L` levels is its first [`Up::words`]`(L)`.
pub type UpFrame = [u64; Up::words(MAX_LEVELS)];

/// Words of one level's cost on the wire: its form's tag, then 29 numbers.
const COST_WORDS: usize = 30;

impl Up {
    /// Bytes on the wire of a message of one level.
    pub const SIZE: usize = Up::wire_size(1);

    /// Words on the wire of a message of `levels` levels: the tick, the
    /// status (two words), and each level's cost.
    pub const fn words(levels: usize) -> usize {
        3 + levels * COST_WORDS
    }

    /// Bytes on the wire of a message of `levels` levels.
    pub const fn wire_size(levels: usize) -> usize {
        8 * Up::words(levels)
    }

    /// A message that carries only a fault (and a zero cost, in the
    /// information form).
    pub fn fault(tick: u64, status: Status) -> Up {
        Up {
            tick,
            status,
            cost: [Cost::Information(Quadratic::ZERO); MAX_LEVELS],
        }
    }

    /// A message with no cost yet, in `form`.
    pub fn empty(tick: u64, form: Form) -> Up {
        Up {
            tick,
            status: Status::OK,
            cost: [Cost::zero(form); MAX_LEVELS],
        }
    }

    /// `from`'s tick, status and first `levels` costs into `self` (the
    /// rest of `self` as it was): a network of `levels` levels reads no
    /// more.
    #[inline]
    pub fn copy_levels(&mut self, from: &Up, levels: usize) {
        self.tick = from.tick;
        self.status = from.status;
        let n = levels.min(MAX_LEVELS);
        self.cost[..n].copy_from_slice(&from.cost[..n]);
    }

    /// The form of the cost carried.
    #[inline]
    pub fn form(&self) -> Form {
        self.cost[0].form()
    }

    /// The cost of the highest level at `V = 0`: at the root of a network of
    /// one level, the optimal cost of the tick ([`Cost::at_rest`]).
    pub fn at_rest(&self) -> f64 {
        self.cost[0].at_rest()
    }

    /// Makes the cost non-finite (a fault injected for tests of the fault path).
    pub fn poison(&mut self) {
        match &mut self.cost[0] {
            Cost::Information(q) => q.gamma = f64::NAN,
            Cost::SquareRoot(f) => f.rho = f64::NAN,
        }
    }

    /// True if every number of the first `levels` levels is finite.
    #[inline]
    pub fn is_finite(&self, levels: usize) -> bool {
        self.cost[..levels.min(MAX_LEVELS)]
            .iter()
            .all(Cost::is_finite)
    }

    /// Its words for a transport, of its first `levels` levels: `out` must
    /// hold [`Up::words`]`(levels)` of them (the rest are left as they are).
    pub fn write_words(&self, levels: usize, out: &mut [u64]) {
        let s = &self.status;
        out[0] = self.tick;
        out[1] = u64::from(s.flags) | u64::from(s.fault) << 32;
        out[2] = u64::from(s.pcu) | u64::from(s.reserved) << 32;
        for (cost, words) in self.cost[..levels]
            .iter()
            .zip(out[3..].chunks_exact_mut(COST_WORDS))
        {
            let (tag, numbers): (u64, [f64; COST_WORDS - 1]) = match cost {
                Cost::Information(q) => (0, bytemuck::cast(*q)),
                Cost::SquareRoot(f) => (1, bytemuck::cast(*f)),
            };
            words[0] = tag;
            for (w, x) in words[1..].iter_mut().zip(numbers) {
                *w = x.to_bits();
            }
        }
    }

    /// Its whole frame (every level).
    pub fn to_frame(&self) -> UpFrame {
        let mut frame = [0; Up::words(MAX_LEVELS)];
        self.write_words(MAX_LEVELS, &mut frame);
        frame
    }

    /// The message of `words` (as [`Up::write_words`] wrote them, of as many
    /// levels as they hold; the levels past them are zero), or why they are
    /// none: a length that is no number of levels, a form this build does
    /// not know, two levels in different forms.
    pub fn from_words(words: &[u64]) -> Result<Up, DecodeError> {
        let bad = |tag: u64, what| DecodeError {
            tag: u32::try_from(tag).unwrap_or(u32::MAX),
            what,
        };
        let levels = words.len().saturating_sub(3) / COST_WORDS;
        if levels == 0 || levels > MAX_LEVELS || words.len() != Up::words(levels) {
            return Err(bad(
                words.len() as u64,
                "an up message whose length is no number of levels",
            ));
        }
        let half = |w: u64, high: bool| (if high { w >> 32 } else { w }) as u32;
        let mut up = Up {
            tick: words[0],
            status: Status {
                flags: half(words[1], false),
                fault: half(words[1], true),
                pcu: half(words[2], false),
                reserved: half(words[2], true),
            },
            cost: [Cost::Information(Quadratic::ZERO); MAX_LEVELS],
        };
        for (k, chunk) in words[3..].chunks_exact(COST_WORDS).enumerate() {
            let mut numbers = [0.0; COST_WORDS - 1];
            for (x, w) in numbers.iter_mut().zip(&chunk[1..]) {
                *x = f64::from_bits(*w);
            }
            up.cost[k] = match chunk[0] {
                0 => Cost::Information(bytemuck::cast(numbers)),
                1 => Cost::SquareRoot(bytemuck::cast::<_, Factor>(numbers)),
                tag => {
                    return Err(bad(
                        tag,
                        "an up message whose cost is in a form this build does not know",
                    ))
                }
            };
            if up.cost[k].form() != up.cost[0].form() {
                return Err(bad(chunk[0], "an up message whose levels are in two forms"));
            }
        }
        let form = up.cost[0].form();
        for c in &mut up.cost[levels..] {
            *c = Cost::zero(form);
        }
        Ok(up)
    }
}
