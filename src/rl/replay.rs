//! The replay buffer: a ring of transitions, sampled uniformly with replacement.
//!
//! Each transition stores (s, a_executed, reward_scaled, s', terminated, truncated) and, for
//! WAC, the blend weight lambda, the watcher's action a_W and its integrator state before the
//! step (docs/method.md §2.3, §5.5). Terminated and truncated are kept apart, so a
//! time-limit cut still bootstraps unless `timeout_is_terminal` asks for PARL's behaviour.
//! Storage is flat vectors of the training float type, grown as transitions arrive (a short run
//! does not reserve the whole capacity); sampling writes straight into a preallocated
//! [`Minibatch`] and allocates nothing. For checkpoints, the transitions since the last one are
//! cut out as a segment ([`Replay::segment`]) and a buffer is rebuilt from its segments
//! ([`Replay::from_segments`]), so the buffer is never rewritten whole.

use rand::RngExt;

use crate::error::{Error, Result};
use crate::nn::{Float, TensorSet};
use crate::rl::ac::Minibatch;
use crate::seeding::Rng;
use crate::task::{ACT_DIM, Action};

/// One transition, as pushed by the training loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<'a> {
    /// Network observation before the step.
    pub s: &'a [f64],
    /// The action executed (normalised), i.e. after any blend.
    pub a: &'a Action,
    /// The scaled reward.
    pub r: f64,
    /// Network observation after the step (as long as `s`).
    pub s2: &'a [f64],
    /// The step ended the episode in a crash.
    pub terminated: bool,
    /// The step reached the time limit.
    pub truncated: bool,
    /// Watcher blend weight used for the step (0 outside WAC).
    pub lambda: f64,
    /// The watcher's action (normalised; zeros outside WAC).
    pub a_w: &'a Action,
    /// The watcher's integrators before the step (z, x, y).
    pub integ: [f64; 3],
}

/// A ring buffer of transitions in float type `T`.
#[derive(Clone, Debug)]
pub struct Replay<T> {
    capacity: usize,
    len: usize,
    next: usize,
    /// Transitions pushed so far (the next one is number `pushed`).
    pushed: u64,
    /// Values per observation (set by the first push, or by the segments it is rebuilt from).
    obs_dim: usize,
    s: Vec<T>,
    a: Vec<T>,
    r: Vec<T>,
    s2: Vec<T>,
    term: Vec<T>,
    trunc: Vec<T>,
    lambda: Vec<T>,
    a_w: Vec<T>,
    integ: Vec<f64>,
}

/// The stored fields and their widths (0: the observation's, `obs_dim`).
const FIELDS: [(&str, usize); 8] = [
    ("s", 0),
    ("a", ACT_DIM),
    ("r", 1),
    ("s2", 0),
    ("terminated", 1),
    ("truncated", 1),
    ("lambda", 1),
    ("a_w", ACT_DIM),
];

impl<T: Float> Replay<T> {
    /// An empty buffer holding at most `capacity` transitions.
    pub fn new(capacity: usize) -> Self {
        Replay {
            capacity: capacity.max(1),
            len: 0,
            next: 0,
            pushed: 0,
            obs_dim: 0,
            s: Vec::new(),
            a: Vec::new(),
            r: Vec::new(),
            s2: Vec::new(),
            term: Vec::new(),
            trunc: Vec::new(),
            lambda: Vec::new(),
            a_w: Vec::new(),
            integ: Vec::new(),
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Most transitions held.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Values per stored observation (0 before the first push).
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The width of field `width` of [`FIELDS`] (0: the observation's).
    fn width(&self, width: usize) -> usize {
        if width == 0 { self.obs_dim } else { width }
    }

    /// Store a transition, overwriting the oldest once full. Every transition of a buffer has
    /// observations of the same length (the first push sets it).
    pub fn push(&mut self, t: &Transition<'_>) {
        if self.len == 0 && self.next == 0 {
            self.obs_dim = t.s.len();
        }
        assert!(
            t.s.len() == self.obs_dim && t.s2.len() == self.obs_dim,
            "a transition's observations have {} and {} values, the buffer's {}",
            t.s.len(),
            t.s2.len(),
            self.obs_dim
        );
        let obs_dim = self.obs_dim;
        let i = self.next;
        let put = |v: &mut Vec<T>, width: usize, x: &[f64]| {
            if v.len() < (i + 1) * width {
                v.extend(x.iter().map(|&x| T::of_f64(x)));
            } else {
                for (d, &x) in v[i * width..(i + 1) * width].iter_mut().zip(x) {
                    *d = T::of_f64(x);
                }
            }
        };
        put(&mut self.s, obs_dim, t.s);
        put(&mut self.a, ACT_DIM, t.a);
        put(&mut self.r, 1, &[t.r]);
        put(&mut self.s2, obs_dim, t.s2);
        put(&mut self.term, 1, &[f64::from(u8::from(t.terminated))]);
        put(&mut self.trunc, 1, &[f64::from(u8::from(t.truncated))]);
        put(&mut self.lambda, 1, &[t.lambda]);
        put(&mut self.a_w, ACT_DIM, t.a_w);
        if self.integ.len() < (i + 1) * 3 {
            self.integ.extend_from_slice(&t.integ);
        } else {
            self.integ[i * 3..i * 3 + 3].copy_from_slice(&t.integ);
        }
        self.next = (self.next + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        self.pushed += 1;
    }

    /// Draw `batch.len()` transitions uniformly with replacement into `batch`; their indices go
    /// to `idx` (for [`Replay::integrators`]). `timeout_is_terminal` folds truncation into the
    /// terminal mask. Panics if the buffer is empty or holds observations of another width than
    /// the minibatch's.
    pub fn sample(
        &self,
        rng: &mut Rng,
        batch: &mut Minibatch<T>,
        idx: &mut Vec<usize>,
        timeout_is_terminal: bool,
    ) {
        assert!(self.len > 0, "sampling an empty replay buffer");
        let n = batch.len();
        assert!(
            batch.s.nrows() == self.obs_dim && batch.s2.nrows() == self.obs_dim,
            "minibatch of {}-value observations from a replay buffer of {}-value ones",
            batch.s.nrows(),
            self.obs_dim
        );
        idx.clear();
        idx.extend((0..n).map(|_| rng.random_range(0..self.len)));
        let copy = |dst: &mut [T], src: &[T], width: usize| {
            for (j, &i) in idx.iter().enumerate() {
                dst[j * width..(j + 1) * width].copy_from_slice(&src[i * width..(i + 1) * width]);
            }
        };
        copy(batch.s.as_mut_slice(), &self.s, self.obs_dim);
        copy(batch.a.as_mut_slice(), &self.a, ACT_DIM);
        copy(batch.r.as_mut_slice(), &self.r, 1);
        copy(batch.s2.as_mut_slice(), &self.s2, self.obs_dim);
        copy(batch.terminated.as_mut_slice(), &self.term, 1);
        copy(batch.lambda.as_mut_slice(), &self.lambda, 1);
        copy(batch.a_w.as_mut_slice(), &self.a_w, ACT_DIM);
        if timeout_is_terminal {
            for (d, &i) in batch.terminated.as_mut_slice().iter_mut().zip(idx.iter()) {
                if self.trunc[i] > T::zero() {
                    *d = T::one();
                }
            }
        }
    }

    /// The stored integrator state (z, x, y) of transition `i`.
    pub fn integrators(&self, i: usize) -> [f64; 3] {
        [
            self.integ[3 * i],
            self.integ[3 * i + 1],
            self.integ[3 * i + 2],
        ]
    }

    /// Transitions pushed since the buffer was made; transition `i` (counting from 0) lives in
    /// slot `i % capacity` until it is overwritten.
    pub fn pushed(&self) -> u64 {
        self.pushed
    }

    /// The transitions numbered `from..self.pushed()` that are still held (older ones were
    /// overwritten and are skipped) as one segment: a [`TensorSet`] under `replay.*`, with
    /// metadata `replay.from` and `replay.to` (for the segment log of the checkpoints, which
    /// makes the buffer recoverable without rewriting it whole).
    pub fn segment(&self, from: u64) -> Result<TensorSet> {
        let oldest = self.pushed - self.len as u64;
        let from = from.clamp(oldest, self.pushed);
        let n = (self.pushed - from) as usize;
        let cap = self.capacity as u64;
        let slots: Vec<usize> = (from..self.pushed).map(|i| (i % cap) as usize).collect();
        let rows = |v: &[T], width: usize| -> Vec<T> {
            let mut out = Vec::with_capacity(n * width);
            for &k in &slots {
                out.extend_from_slice(&v[k * width..(k + 1) * width]);
            }
            out
        };
        let mut set = TensorSet::new();
        for ((name, width), v) in FIELDS.iter().zip(self.fields()) {
            let width = self.width(*width);
            set.insert(&format!("replay.{name}"), &[n, width], &rows(v, width))?;
        }
        let mut integ = Vec::with_capacity(n * 3);
        for &k in &slots {
            integ.extend_from_slice(&self.integ[k * 3..k * 3 + 3]);
        }
        set.insert("replay.integ", &[n, 3], &integ)?;
        set.set_meta("replay.from", from.to_string());
        set.set_meta("replay.to", self.pushed.to_string());
        Ok(set)
    }

    /// The numbers `(from, to)` of the transitions in a segment written by [`Replay::segment`].
    pub fn segment_range(set: &TensorSet) -> Result<(u64, u64)> {
        let meta = |k: &str| -> Result<u64> {
            set.require_meta(k)?
                .parse()
                .map_err(|_| Error::Model(format!("{}: metadata {k} is not a count", set.origin())))
        };
        let (from, to) = (meta("replay.from")?, meta("replay.to")?);
        if from > to {
            return Err(Error::Model(format!(
                "{}: replay segment from {from} to {to} runs backwards",
                set.origin()
            )));
        }
        Ok((from, to))
    }

    /// The buffer of `capacity` after `pushed` transitions, rebuilt from `segments` (in order,
    /// each starting where the one before ended, together covering at least the transitions
    /// still held, `pushed - min(pushed, capacity)..pushed`). Equal, slot for slot, to the
    /// buffer that wrote them.
    pub fn from_segments(capacity: usize, pushed: u64, segments: &[TensorSet]) -> Result<Self> {
        let mut r = Replay::new(capacity);
        let cap = r.capacity as u64;
        let len = pushed.min(cap) as usize;
        let need = pushed - len as u64;
        r.len = len;
        r.pushed = pushed;
        r.next = (pushed % cap) as usize;
        // The observation width: that of the segments holding transitions (all alike), 0 for
        // an empty buffer.
        r.obs_dim = segments
            .iter()
            .filter_map(|set| set.shape("replay.s"))
            .find(|shape| shape.first().is_some_and(|&n| n > 0))
            .and_then(|shape| shape.get(1).copied())
            .unwrap_or(0);
        let widths = FIELDS.map(|(_, w)| r.width(w));
        for (width, v) in widths.iter().zip(r.fields_mut()) {
            v.resize(len * width, T::zero());
        }
        r.integ.resize(len * 3, 0.0);
        let mut at = need;
        for set in segments {
            let (from, to) = Self::segment_range(set)?;
            if from > at {
                return Err(Error::Model(format!(
                    "{}: replay segment starts at transition {from}, expected {at} or before (a segment is missing)",
                    set.origin()
                )));
            }
            let n = (to - from) as usize;
            let skip = (at - from) as usize;
            for (((name, _), width), v) in FIELDS.iter().zip(widths).zip(r.fields_mut()) {
                let src = set.get::<T>(&format!("replay.{name}"), &[n, width])?;
                for j in skip..n {
                    let k = ((from + j as u64) % cap) as usize;
                    v[k * width..(k + 1) * width].copy_from_slice(&src[j * width..(j + 1) * width]);
                }
            }
            let src = set.get::<f64>("replay.integ", &[n, 3])?;
            for j in skip..n {
                let k = ((from + j as u64) % cap) as usize;
                r.integ[k * 3..k * 3 + 3].copy_from_slice(&src[j * 3..j * 3 + 3]);
            }
            at = at.max(to);
        }
        if at != pushed {
            return Err(Error::Model(format!(
                "replay segments end at transition {at}, the checkpoint needs {pushed}"
            )));
        }
        Ok(r)
    }

    fn fields(&self) -> [&Vec<T>; 8] {
        [
            &self.s,
            &self.a,
            &self.r,
            &self.s2,
            &self.term,
            &self.trunc,
            &self.lambda,
            &self.a_w,
        ]
    }

    fn fields_mut(&mut self) -> [&mut Vec<T>; 8] {
        [
            &mut self.s,
            &mut self.a,
            &mut self.r,
            &mut self.s2,
            &mut self.term,
            &mut self.trunc,
            &mut self.lambda,
            &mut self.a_w,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeding;
    use crate::task::OBS_DIM;

    fn push<T: Float>(r: &mut Replay<T>, k: usize, terminated: bool, truncated: bool) {
        let s = [k as f64; OBS_DIM];
        let s2 = [k as f64 + 0.5; OBS_DIM];
        let a = [0.1 * k as f64; ACT_DIM];
        r.push(&Transition {
            s: &s,
            a: &a,
            r: k as f64,
            s2: &s2,
            terminated,
            truncated,
            lambda: 0.25,
            a_w: &a,
            integ: [k as f64, 0.0, 1.0],
        });
    }

    #[test]
    fn ring_wraps_and_keeps_the_newest() {
        let mut r = Replay::<f32>::new(3);
        for k in 0..5 {
            push(&mut r, k, false, false);
        }
        assert_eq!(r.len(), 3);
        // Slots hold 3, 4, 2 (the oldest, 0 and 1, were overwritten).
        let mut held: Vec<f32> = r.r.clone();
        held.sort_by(f32::total_cmp);
        assert_eq!(held, vec![2.0, 3.0, 4.0]);
        assert_eq!(r.integrators(0)[0], 3.0);
        let mut b = Minibatch::<f32>::new(OBS_DIM, ACT_DIM, 64);
        let mut idx = Vec::new();
        r.sample(&mut seeding::stream(0, "t"), &mut b, &mut idx, false);
        for j in 0..64 {
            let k = b.r[(0, j)];
            assert!((2.0..=4.0).contains(&k));
            assert_eq!(b.s[(0, j)], k, "columns stay aligned");
            assert_eq!(b.s2[(15, j)], k + 0.5);
            assert!((b.a[(3, j)] - 0.1 * k).abs() < 1e-6);
            assert_eq!(b.lambda[(0, j)], 0.25);
        }
    }

    #[test]
    fn truncation_bootstraps_unless_asked_otherwise() {
        let mut r = Replay::<f64>::new(10);
        push(&mut r, 0, true, false);
        push(&mut r, 1, false, true);
        push(&mut r, 2, false, false);
        let mut b = Minibatch::<f64>::new(OBS_DIM, ACT_DIM, 200);
        let mut idx = Vec::new();
        for (timeout_terminal, want) in [(false, [1.0, 0.0, 0.0]), (true, [1.0, 1.0, 0.0])] {
            r.sample(
                &mut seeding::stream(1, "t"),
                &mut b,
                &mut idx,
                timeout_terminal,
            );
            for j in 0..200 {
                let k = b.r[(0, j)] as usize;
                assert_eq!(b.terminated[(0, j)], want[k], "transition {k}");
            }
        }
    }

    #[test]
    fn sampling_is_uniform_and_seeded() {
        let mut r = Replay::<f32>::new(100);
        for k in 0..4 {
            push(&mut r, k, false, false);
        }
        let mut b = Minibatch::<f32>::new(OBS_DIM, ACT_DIM, 4000);
        let (mut i1, mut i2) = (Vec::new(), Vec::new());
        r.sample(&mut seeding::stream(2, "t"), &mut b, &mut i1, false);
        let mut counts = [0; 4];
        for j in 0..4000 {
            counts[b.r[(0, j)] as usize] += 1;
        }
        assert!(counts.iter().all(|c| (900..1100).contains(c)), "{counts:?}");
        r.sample(&mut seeding::stream(2, "t"), &mut b, &mut i2, false);
        assert_eq!(i1, i2);
    }

    fn same<T: Float>(p: &Replay<T>, q: &Replay<T>) -> bool {
        let bits = |r: &Replay<T>| -> Vec<f64> {
            r.fields()
                .iter()
                .flat_map(|v| v.iter().map(|x| x.as_f64()))
                .chain(r.integ.iter().copied())
                .collect()
        };
        (p.capacity, p.len, p.next, p.pushed) == (q.capacity, q.len, q.next, q.pushed)
            && bits(p)
                .iter()
                .zip(bits(q).iter())
                .all(|(a, b)| a.to_bits() == b.to_bits())
            && bits(p).len() == bits(q).len()
    }

    #[test]
    fn segments_rebuild_the_ring_slot_for_slot() {
        // Capacity 4, segments cut at 3, 5 and 11 pushes: the first ones wrapped over.
        let mut r = Replay::<f32>::new(4);
        let mut segs = Vec::new();
        let mut logged = 0;
        for k in 0..11 {
            push(&mut r, k, k == 2, k == 5);
            if [3, 5, 11].contains(&(k + 1)) {
                let bytes = r.segment(logged).unwrap().to_bytes().unwrap();
                segs.push(TensorSet::from_bytes(&bytes, "mem").unwrap());
                logged = r.pushed();
            }
        }
        // Only what is still held is needed: the last segment alone suffices here.
        let back = Replay::<f32>::from_segments(4, 11, &segs).unwrap();
        assert!(same(&back, &r));
        assert!(same(
            &Replay::<f32>::from_segments(4, 11, &segs[2..]).unwrap(),
            &r
        ));
        // Short of capacity: [0, 3) and [3, 5) rebuild the ring after 5 pushes.
        let mut r5 = Replay::<f32>::new(4);
        for k in 0..5 {
            push(&mut r5, k, k == 2, k == 5);
        }
        assert!(same(
            &Replay::<f32>::from_segments(4, 5, &segs[..2]).unwrap(),
            &r5
        ));
        // A missing segment, or one short of the end, is an error naming it.
        let e = Replay::<f32>::from_segments(4, 5, &segs[1..2]).unwrap_err();
        assert!(e.to_string().contains("a segment is missing"), "{e}");
        let e = Replay::<f32>::from_segments(4, 6, &segs[..2]).unwrap_err();
        assert!(e.to_string().contains("end at transition 5"), "{e}");
    }

    #[test]
    fn an_empty_segment_is_fine() {
        let r = Replay::<f64>::new(8);
        let set = r.segment(0).unwrap();
        assert_eq!(Replay::<f64>::segment_range(&set).unwrap(), (0, 0));
        let back = Replay::<f64>::from_segments(8, 0, &[set]).unwrap();
        assert!(same(&back, &r));
    }
}
