//! The number type the plant's equations are written over (`robot::batch`): one robot (`f32`)
//! or [`LANES`] robots side by side ([`F8`]), one per vector lane.
//!
//! Every operation of [`F8`] is the `f32` operation lane by lane, in a form the compiler packs
//! into vector instructions; branches of the equations become [`Lane::select`]s between
//! values both computed, so a lane gets the bits its robot gets stepped alone.

use std::ops::{Add, BitAnd, BitOr, Div, Mul, Neg, Not, Sub};

/// Robots in one [`F8`].
pub const LANES: usize = 8;

/// A plant number: `f32` or [`F8`].
pub trait Lane:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// A condition per lane.
    type Mask: Copy
        + BitOr<Output = Self::Mask>
        + BitAnd<Output = Self::Mask>
        + Not<Output = Self::Mask>;
    /// Every lane `v`.
    fn splat(v: f32) -> Self;
    /// Every lane `b`.
    fn mask(b: bool) -> Self::Mask;
    /// `self · a + b`, rounded once (`f32::mul_add`).
    fn mul_add(self, a: Self, b: Self) -> Self;
    /// `f32::max`.
    fn max(self, o: Self) -> Self;
    /// `f32::min`.
    fn min(self, o: Self) -> Self;
    /// `f32::clamp` (lo ≤ hi).
    fn clamp(self, lo: Self, hi: Self) -> Self;
    /// `f32::abs`.
    fn abs(self) -> Self;
    /// `f32::round_ties_even`.
    fn round_ties_even(self) -> Self;
    /// `self < o`.
    fn lt(self, o: Self) -> Self::Mask;
    /// `self > o`.
    fn gt(self, o: Self) -> Self::Mask;
    /// `self >= o`.
    fn ge(self, o: Self) -> Self::Mask;
    /// `a` where `m`, else `b`.
    fn select(m: Self::Mask, a: Self, b: Self) -> Self;
    /// Whether `m` holds in any lane.
    fn any(m: Self::Mask) -> bool;
    /// For integer-valued `n`: whether bit 0 and bit 1 of `n as i32` are set.
    fn quadrant(n: Self) -> (Self::Mask, Self::Mask);
    /// `f32::sin_cos` where `m`, else `(s, c)`.
    fn sin_cos_where(self, m: Self::Mask, s: Self, c: Self) -> (Self, Self);
}

impl Lane for f32 {
    type Mask = bool;
    #[inline(always)]
    fn splat(v: f32) -> Self {
        v
    }
    #[inline(always)]
    fn mask(b: bool) -> bool {
        b
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        f32::mul_add(self, a, b)
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        f32::max(self, o)
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        f32::min(self, o)
    }
    #[inline(always)]
    fn clamp(self, lo: Self, hi: Self) -> Self {
        f32::clamp(self, lo, hi)
    }
    #[inline(always)]
    fn abs(self) -> Self {
        f32::abs(self)
    }
    #[inline(always)]
    fn round_ties_even(self) -> Self {
        f32::round_ties_even(self)
    }
    #[inline(always)]
    fn lt(self, o: Self) -> bool {
        self < o
    }
    #[inline(always)]
    fn gt(self, o: Self) -> bool {
        self > o
    }
    #[inline(always)]
    fn ge(self, o: Self) -> bool {
        self >= o
    }
    #[inline(always)]
    fn select(m: bool, a: Self, b: Self) -> Self {
        if m {
            a
        } else {
            b
        }
    }
    #[inline(always)]
    fn any(m: bool) -> bool {
        m
    }
    #[inline(always)]
    fn quadrant(n: Self) -> (bool, bool) {
        let q = (n as i32) & 3;
        (q & 1 != 0, q & 2 != 0)
    }
    #[inline(always)]
    fn sin_cos_where(self, m: bool, s: Self, c: Self) -> (Self, Self) {
        if m {
            self.sin_cos()
        } else {
            (s, c)
        }
    }
}

/// [`LANES`] f32s, one robot's number in each lane.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct F8(pub [f32; LANES]);

/// [`LANES`] conditions, one per lane of an [`F8`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct M8(pub [bool; LANES]);

impl M8 {
    /// Lane l's condition.
    #[inline(always)]
    pub fn get(self, l: usize) -> bool {
        self.0[l]
    }

    /// From one condition per lane.
    #[inline(always)]
    pub fn from_fn(f: impl Fn(usize) -> bool) -> M8 {
        M8(std::array::from_fn(f))
    }
}

/// Lane by lane.
macro_rules! lanewise {
    ($($a:ident),+ => $e:expr) => {
        F8(std::array::from_fn(|l| {
            $(let $a = $a.0[l];)+
            $e
        }))
    };
}

impl Add for F8 {
    type Output = F8;
    #[inline(always)]
    fn add(self, o: F8) -> F8 {
        let a = self;
        lanewise!(a, o => a + o)
    }
}
impl Sub for F8 {
    type Output = F8;
    #[inline(always)]
    fn sub(self, o: F8) -> F8 {
        let a = self;
        lanewise!(a, o => a - o)
    }
}
impl Mul for F8 {
    type Output = F8;
    #[inline(always)]
    fn mul(self, o: F8) -> F8 {
        let a = self;
        lanewise!(a, o => a * o)
    }
}
impl Div for F8 {
    type Output = F8;
    #[inline(always)]
    fn div(self, o: F8) -> F8 {
        let a = self;
        lanewise!(a, o => a / o)
    }
}
impl Neg for F8 {
    type Output = F8;
    #[inline(always)]
    fn neg(self) -> F8 {
        let a = self;
        lanewise!(a => -a)
    }
}
impl BitOr for M8 {
    type Output = M8;
    #[inline(always)]
    fn bitor(self, o: M8) -> M8 {
        M8(std::array::from_fn(|l| self.0[l] | o.0[l]))
    }
}
impl BitAnd for M8 {
    type Output = M8;
    #[inline(always)]
    fn bitand(self, o: M8) -> M8 {
        M8(std::array::from_fn(|l| self.0[l] & o.0[l]))
    }
}
impl Not for M8 {
    type Output = M8;
    #[inline(always)]
    fn not(self) -> M8 {
        M8(self.0.map(|b| !b))
    }
}

/// A mask from a comparison lane by lane.
#[inline(always)]
fn compare(a: F8, b: F8, f: impl Fn(f32, f32) -> bool) -> M8 {
    M8::from_fn(|l| f(a.0[l], b.0[l]))
}

impl Lane for F8 {
    type Mask = M8;
    #[inline(always)]
    fn splat(v: f32) -> Self {
        F8([v; LANES])
    }
    #[inline(always)]
    fn mask(b: bool) -> M8 {
        M8([b; LANES])
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        let s = self;
        lanewise!(s, a, b => s.mul_add(a, b))
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        let a = self;
        lanewise!(a, o => a.max(o))
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        let a = self;
        lanewise!(a, o => a.min(o))
    }
    #[inline(always)]
    fn clamp(self, lo: Self, hi: Self) -> Self {
        // `f32::clamp`'s own steps, without its check that lo ≤ hi (a lane the equations
        // select away may hold anything).
        let x = self;
        lanewise!(x, lo, hi => {
            let x = if x < lo { lo } else { x };
            if x > hi { hi } else { x }
        })
    }
    #[inline(always)]
    fn abs(self) -> Self {
        let a = self;
        lanewise!(a => a.abs())
    }
    #[inline(always)]
    fn round_ties_even(self) -> Self {
        let a = self;
        lanewise!(a => a.round_ties_even())
    }
    #[inline(always)]
    fn lt(self, o: Self) -> M8 {
        compare(self, o, |a, b| a < b)
    }
    #[inline(always)]
    fn gt(self, o: Self) -> M8 {
        compare(self, o, |a, b| a > b)
    }
    #[inline(always)]
    fn ge(self, o: Self) -> M8 {
        compare(self, o, |a, b| a >= b)
    }
    #[inline(always)]
    fn select(m: M8, a: Self, b: Self) -> Self {
        F8(std::array::from_fn(
            |l| if m.get(l) { a.0[l] } else { b.0[l] },
        ))
    }
    #[inline(always)]
    fn any(m: M8) -> bool {
        m.0.iter().any(|&b| b)
    }
    #[inline(always)]
    fn quadrant(n: Self) -> (M8, M8) {
        // n + 1.5·2^23 is exact for integer |n| < 2^22 and holds n mod 4 in its low bits
        // (two's complement), as `n as i32` does; a NaN is quadrant 0, as `NaN as i32` = 0.
        // Larger n are angles beyond `SINCOS_FAST_MAX`, which take `sin_cos` instead.
        let q: [u32; LANES] = n.0.map(|v| (v + 12_582_912.0).to_bits() & 3);
        let nan = compare(n, n, |a, b| a != b);
        let odd = M8::from_fn(|l| q[l] & 1 != 0);
        let two = M8::from_fn(|l| q[l] & 2 != 0);
        (odd & !nan, two & !nan)
    }
    #[inline(always)]
    fn sin_cos_where(self, m: M8, s: Self, c: Self) -> (Self, Self) {
        let (mut s, mut c) = (s, c);
        for l in 0..LANES {
            if m.get(l) {
                (s.0[l], c.0[l]) = self.0[l].sin_cos();
            }
        }
        (s, c)
    }
}
