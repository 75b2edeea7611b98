//! The input delay line: the last N = D/dt commanded inputs.

/// Fixed-capacity ring buffer of `len` inputs of width `nv`. The input pushed
/// at step k comes out (is applied to the plant) at step k + len. Nothing is
/// allocated after construction.
#[derive(Clone, Debug)]
pub struct DelayLine {
    buf: Vec<f64>,
    head: usize,
    len: usize,
    nv: usize,
}

impl DelayLine {
    /// A line of `len` inputs, each pre-filled with `fill` (length nv).
    pub fn new(len: usize, fill: &[f64]) -> DelayLine {
        let nv = fill.len();
        let mut buf = Vec::with_capacity(len * nv);
        for _ in 0..len {
            buf.extend_from_slice(fill);
        }
        DelayLine { buf, head: 0, len, nv }
    }

    /// Number of inputs held (N).
    #[inline(always)]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the line holds no input (no delay).
    #[inline(always)]
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The i-th oldest input (i = 0 is applied next), length nv.
    #[inline(always)]
    pub fn get(&self, i: usize) -> &[f64] {
        let slot = (self.head + i) % self.len;
        &self.buf[slot * self.nv..(slot + 1) * self.nv]
    }

    /// Push the newest input and write the oldest one, which leaves the line
    /// now, into `applied`. With no delay the new input is applied at once.
    #[inline(always)]
    pub fn push(&mut self, newest: &[f64], applied: &mut [f64]) {
        if self.len == 0 {
            applied.copy_from_slice(newest);
            return;
        }
        let slot = &mut self.buf[self.head * self.nv..(self.head + 1) * self.nv];
        applied.copy_from_slice(slot);
        slot.copy_from_slice(newest);
        self.head = (self.head + 1) % self.len;
    }

    /// Copy the contents, oldest first, into `out` (length N·nv).
    pub fn copy_oldest_first(&self, out: &mut [f64]) {
        let split = self.head * self.nv;
        let tail = self.buf.len() - split;
        out[..tail].copy_from_slice(&self.buf[split..]);
        out[tail..].copy_from_slice(&self.buf[..split]);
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
    fn no_delay_passes_through() {
        let mut line = DelayLine::new(0, &[7.0]);
        let mut out = [0.0];
        line.push(&[3.0], &mut out);
        assert_eq!(out, [3.0]);
        assert!(line.is_empty());
    }
}
