//! The input delay line: the inputs the plant will receive, in order.

/// Ring buffer of inputs of width `nv`, oldest first: the inputs the plant
/// receives at the coming steps. With a fixed delay it always holds N = D/dt
/// of them and the input pushed at step k comes out at step k + N
/// ([`push`](DelayLine::push)); with a time-varying delay its length varies
/// within its capacity ([`push_repeated`](DelayLine::push_repeated), see
/// [`crate::sim::delay`]). Nothing is allocated after construction.
#[derive(Clone, Debug)]
pub struct DelayLine {
    buf: Vec<f64>,
    head: usize,
    len: usize,
    cap: usize,
    nv: usize,
}

impl DelayLine {
    /// A line of `len` inputs, each pre-filled with `fill` (length nv).
    pub fn new(len: usize, fill: &[f64]) -> DelayLine {
        DelayLine::with_capacity(len, len, fill)
    }

    /// A line of `len` inputs pre-filled with `fill`, with room for `cap ≥ len`.
    pub fn with_capacity(cap: usize, len: usize, fill: &[f64]) -> DelayLine {
        let (nv, cap) = (fill.len(), cap.max(len));
        let mut buf = Vec::with_capacity(cap * nv);
        for _ in 0..cap {
            buf.extend_from_slice(fill);
        }
        DelayLine { buf, head: 0, len, cap, nv }
    }

    /// Number of inputs held (N).
    #[inline(always)]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Components of one input (nv).
    #[inline(always)]
    pub fn width(&self) -> usize {
        self.nv
    }

    /// Whether the line holds no input (no delay).
    #[inline(always)]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The i-th oldest input (i = 0 is applied next), length nv.
    #[inline(always)]
    pub fn get(&self, i: usize) -> &[f64] {
        let slot = (self.head + i) % self.cap;
        &self.buf[slot * self.nv..(slot + 1) * self.nv]
    }

    /// Push the newest input and write the oldest one, which leaves the line
    /// now, into `applied`. With no delay the new input is applied at once.
    /// A full line (the fixed delay's) keeps its length.
    #[inline(always)]
    pub fn push(&mut self, newest: &[f64], applied: &mut [f64]) {
        if self.len < self.cap {
            self.push_repeated(newest, 1, applied);
            return;
        }
        if self.len == 0 {
            applied.copy_from_slice(newest);
            return;
        }
        let slot = &mut self.buf[self.head * self.nv..(self.head + 1) * self.nv];
        applied.copy_from_slice(slot);
        slot.copy_from_slice(newest);
        self.head = (self.head + 1) % self.len;
    }

    /// Append `newest` `count` times, then take the oldest input out into
    /// `applied` (the line must not be empty then). The time-varying delay's
    /// step: `count` is how many steps the plant will apply `newest` (0 when
    /// a later input overtakes it). Panics beyond the capacity (a schedule bug).
    #[inline]
    pub fn push_repeated(&mut self, newest: &[f64], count: usize, applied: &mut [f64]) {
        assert!(self.len + count <= self.cap && self.len + count > 0, "delay line over capacity or empty");
        for _ in 0..count {
            let slot = (self.head + self.len) % self.cap;
            self.buf[slot * self.nv..(slot + 1) * self.nv].copy_from_slice(newest);
            self.len += 1;
        }
        applied.copy_from_slice(&self.buf[self.head * self.nv..(self.head + 1) * self.nv]);
        self.head = (self.head + 1) % self.cap;
        self.len -= 1;
    }

    /// The most inputs it can hold.
    #[inline(always)]
    pub fn capacity(&self) -> usize {
        self.cap
    }

    /// Set every slot, held or not, to `u` (length nv): a line full of one input.
    pub fn fill(&mut self, u: &[f64]) {
        for slot in self.buf.chunks_exact_mut(self.nv.max(1)) {
            slot.copy_from_slice(u);
        }
    }

    /// Hold `len` inputs (at most the capacity), every slot set to `u`: the
    /// line as [`with_capacity`](DelayLine::with_capacity) built it, with
    /// nothing allocated. Panics beyond the capacity.
    pub fn refill(&mut self, len: usize, u: &[f64]) {
        assert!(len <= self.cap, "delay line over capacity");
        self.head = 0;
        self.len = len;
        self.fill(u);
    }

    /// [`refill`](DelayLine::refill) with every component of every slot `value`.
    pub fn refill_constant(&mut self, len: usize, value: f64) {
        assert!(len <= self.cap, "delay line over capacity");
        self.head = 0;
        self.len = len;
        self.buf.fill(value);
    }

    /// Empty the line (its capacity stays).
    pub fn clear(&mut self) {
        self.head = 0;
        self.len = 0;
    }

    /// Append `u` behind the newest input, taking nothing out. Panics beyond the capacity.
    pub fn append(&mut self, u: &[f64]) {
        assert!(self.len < self.cap, "delay line over capacity");
        let slot = (self.head + self.len) % self.cap;
        self.buf[slot * self.nv..(slot + 1) * self.nv].copy_from_slice(u);
        self.len += 1;
    }

    /// Copy the contents, oldest first, into `out` (length len·nv).
    pub fn copy_oldest_first(&self, out: &mut [f64]) {
        let (split, used) = (self.head * self.nv, self.len * self.nv);
        let tail = (self.cap * self.nv - split).min(used);
        out[..tail].copy_from_slice(&self.buf[split..split + tail]);
        out[tail..used].copy_from_slice(&self.buf[..used - tail]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inputs_come_out_len_steps_later_in_order() {
        let mut line = DelayLine::new(3, &[-1.0, -2.0]);
        let mut out = [0.0; 2];
        let mut applied = vec![];
        for k in 0..6 {
            line.push(&[k as f64, 10.0 * k as f64], &mut out);
            applied.push(out);
        }
        assert_eq!(applied[..3], [[-1.0, -2.0]; 3]);
        assert_eq!(applied[3..], [[0.0, 0.0], [1.0, 10.0], [2.0, 20.0]]);
        assert_eq!(line.get(0), &[3.0, 30.0]);
        let mut all = [0.0; 6];
        line.copy_oldest_first(&mut all);
        assert_eq!(all, [3.0, 30.0, 4.0, 40.0, 5.0, 50.0]);
    }

    #[test]
    fn a_varying_line_holds_repeats_and_skips() {
        let mut line = DelayLine::with_capacity(4, 1, &[-1.0]);
        let mut out = [0.0];
        line.push_repeated(&[1.0], 3, &mut out); // [-1, 1, 1, 1] → -1 out
        assert_eq!(out, [-1.0]);
        assert_eq!(line.len(), 3);
        line.push_repeated(&[2.0], 0, &mut out); // 2 is overtaken; [1, 1] → 1 out
        line.push_repeated(&[3.0], 2, &mut out); // [1, 1, 3, 3] → 1 out
        assert_eq!(out, [1.0]);
        let mut all = [0.0; 3];
        line.copy_oldest_first(&mut all);
        assert_eq!(all, [1.0, 3.0, 3.0]);
        assert_eq!((line.get(0), line.get(2)), (&[1.0][..], &[3.0][..]));
    }

    #[test]
    fn no_delay_passes_through() {
        let mut line = DelayLine::new(0, &[7.0]);
        let mut out = [0.0];
        line.push(&[3.0], &mut out);
        assert_eq!(out, [3.0]);
        assert!(line.is_empty());
    }
}
