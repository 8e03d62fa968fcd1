//! How the splat carries attribute channels: the winners' elements gathered from their sources, or a channel small
//! enough (≤ 24 bits per element, such as RGB) carried in the z-buffer key itself.

use super::*;

impl ChannelData {
    /// Sets `self` to `winners.len() · components` values: element i is element `local` of `sources[slot]` for
    /// `winners[i] = (slot, local)`, or zeros for `slot = u32::MAX`. Keeps the allocation.
    pub(crate) fn fill_winners(&mut self, sources: &[&Self], winners: &[(u32, u32)], components: usize) {
        fn fill<T: Copy + Default>(dst: &mut Vec<T>, srcs: &[&[T]], winners: &[(u32, u32)], components: usize) {
            // Every element is written below, so only a size change costs a fill.
            dst.resize(winners.len() * components, T::default());
            // Fixed-size copies for the common widths (see `extend_gather`); empty pixels get zeros.
            match components {
                1 => {
                    for (d, &(slot, local)) in dst.iter_mut().zip(winners) {
                        *d = srcs.get(slot as usize).and_then(|s| s.get(local as usize)).copied().unwrap_or_default();
                    }
                }
                3 => {
                    for (d, &(slot, local)) in dst.chunks_exact_mut(3).zip(winners) {
                        let s = 3 * local as usize;
                        let value = match srcs.get(slot as usize).and_then(|src| src.get(s..s + 3)) {
                            Some(&[a, b, c]) => [a, b, c],
                            _ => [T::default(); 3],
                        };
                        d.copy_from_slice(&value);
                    }
                }
                _ => {
                    for (d, &(slot, local)) in dst.chunks_exact_mut(components).zip(winners) {
                        let s = local as usize * components;
                        match srcs.get(slot as usize).and_then(|src| src.get(s..s + components)) {
                            Some(values) => d.copy_from_slice(values),
                            None => d.fill(T::default()),
                        }
                    }
                }
            }
        }
        macro_rules! typed {
            ($variant:ident, $dst:expr) => {{
                let srcs: Vec<&[_]> = sources
                    .iter()
                    .map(|s| match s {
                        Self::$variant(v) => v.as_slice(),
                        // Layouts are checked before any gather, so variants always agree here.
                        _ => &[],
                    })
                    .collect();
                fill($dst, &srcs, winners, components)
            }};
        }
        match self {
            Self::U8(d) => typed!(U8, d),
            Self::U16(d) => typed!(U16, d),
            Self::U32(d) => typed!(U32, d),
            Self::F32(d) => typed!(F32, d),
        }
    }
}

/// A channel whose elements fit in 24 bits (1–3 bytes, or one u16): the splat can carry the winning point's
/// element in the low bits of its z-buffer key instead of gathering it afterwards.
#[derive(Debug, Clone, Copy)]
pub(crate) enum SmallValues<'a> {
    /// 1–3 bytes per element (RGB: 3), little-endian in the value.
    Bytes(&'a [u8], usize),
    U16(&'a [u16]),
}

impl ChannelData {
    /// The channel as [`SmallValues`], if an element of `components` values fits in 24 bits.
    pub(crate) fn small_values(&self, components: usize) -> Option<SmallValues<'_>> {
        match (self, components) {
            (Self::U8(d), 1..=3) => Some(SmallValues::Bytes(d, components)),
            (Self::U16(d), 1) => Some(SmallValues::U16(d)),
            _ => None,
        }
    }

    /// Sets `self` to one element of `components` values per value (the inverse of [`Self::small_values`]);
    /// keeps the allocation. Inlined, so that it vectorises inside the caller's `pulp` dispatch.
    #[inline(always)]
    pub(crate) fn set_from_small_values(&mut self, values: &[u32], components: usize) {
        match self {
            Self::U8(d) if components == 3 => {
                let n = values.len();
                d.resize(3 * n, 0);
                // A fixed-width loop for RGB over a slice of exactly 3n bytes, so that the bounds checks go and
                // the loop vectorises (the general one below runs an inner loop per element).
                let rgb = &mut d[..3 * n];
                for i in 0..n {
                    let v = values[i];
                    (rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]) = (v as u8, (v >> 8) as u8, (v >> 16) as u8);
                }
            }
            Self::U8(d) => {
                d.resize(values.len() * components, 0);
                for (e, &v) in d.chunks_exact_mut(components).zip(values) {
                    for (k, b) in e.iter_mut().enumerate() {
                        *b = (v >> (8 * k)) as u8;
                    }
                }
            }
            Self::U16(d) => {
                d.clear();
                d.extend(values.iter().map(|&v| v as u16));
            }
            // Only the variants `small_values` accepts are carried.
            Self::U32(_) | Self::F32(_) => {}
        }
    }
}

impl SmallValues<'_> {
    /// Element `i` as a value below 2^24.
    #[inline(always)]
    pub(crate) fn get(&self, i: usize) -> u32 {
        match *self {
            Self::Bytes(d, c) => (0..c).fold(0, |v, k| v | (u32::from(d[c * i + k]) << (8 * k))),
            Self::U16(d) => u32::from(d[i]),
        }
    }
}
