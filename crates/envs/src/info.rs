//! `Info`: the named side values of a reset or step (Gymnasium's `info` dict) without per-step allocation.

use std::fmt;

/// Named `f64` values (scalars or short arrays) returned beside an observation: success flags,
/// reward terms, tool-centre positions. Gymnasium's `info` dict.
///
/// Keys are `&'static str`, so setting one never copies a string. Values live in one flat buffer
/// that [`clear`](Self::clear) empties without freeing: an `Info` reused across steps stops
/// allocating once it has held the largest set of entries an environment writes (after its first
/// step). Environments clear it at the start of every `reset` and `step`; wrappers add entries after
/// the inner environment has written its own.
///
/// ```
/// use envs::Info;
/// let mut info = Info::new();
/// info.set(Info::SUCCESS, 1.0);
/// info.set_slice("tcp_pos", &[0.1, 0.2, 0.3]);
/// assert_eq!(info.get(Info::SUCCESS), Some(1.0));
/// assert_eq!(info.get_slice("tcp_pos"), Some(&[0.1, 0.2, 0.3][..]));
/// info.clear();
/// assert!(info.is_empty());
/// ```
#[derive(Clone, Default, PartialEq)]
pub struct Info {
    slots: Vec<Slot>,
    values: Vec<f64>,
}

#[derive(Clone, Copy, PartialEq)]
struct Slot {
    key: &'static str,
    start: usize,
    len: usize,
}

impl Info {
    /// Key of the task-success flag: `1.0` when the task counts as solved at this step, else `0.0`
    /// (Meta-World's `info['success']`).
    pub const SUCCESS: &'static str = "success";

    /// An empty `Info`.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty `Info` with room for `entries` keys and `values` numbers before it allocates.
    pub fn with_capacity(entries: usize, values: usize) -> Self {
        Self {
            slots: Vec::with_capacity(entries),
            values: Vec::with_capacity(values),
        }
    }

    /// Removes every entry, keeping the memory for reuse.
    pub fn clear(&mut self) {
        self.slots.clear();
        self.values.clear();
    }

    /// Number of entries (keys).
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether there is no entry.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Sets a scalar entry, replacing any earlier value under `key`.
    pub fn set(&mut self, key: &'static str, value: f64) {
        self.set_slice(key, &[value]);
    }

    /// Sets an array entry (e.g. a position), replacing any earlier value under `key`.
    pub fn set_slice(&mut self, key: &'static str, values: &[f64]) {
        if let Some(i) = self.position(key) {
            let slot = self.slots[i];
            if slot.len == values.len() {
                self.values[slot.start..slot.start + slot.len].copy_from_slice(values);
                return;
            }
            // Different length: drop the old entry (no allocation) and append the new one.
            self.values.drain(slot.start..slot.start + slot.len);
            self.slots.remove(i);
            for later in &mut self.slots[i..] {
                later.start -= slot.len;
            }
        }
        self.slots.push(Slot {
            key,
            start: self.values.len(),
            len: values.len(),
        });
        self.values.extend_from_slice(values);
    }

    /// The scalar under `key`; `None` if absent or if the entry is not a single number.
    pub fn get(&self, key: &str) -> Option<f64> {
        match self.get_slice(key)? {
            [v] => Some(*v),
            _ => None,
        }
    }

    /// The values under `key` (a scalar is a slice of length 1); `None` if absent.
    pub fn get_slice(&self, key: &str) -> Option<&[f64]> {
        let slot = self.slots[self.position(key)?];
        Some(&self.values[slot.start..slot.start + slot.len])
    }

    /// Whether `key` is present.
    pub fn contains(&self, key: &str) -> bool {
        self.position(key).is_some()
    }

    /// The entries in insertion order.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, &[f64])> + '_ {
        self.slots
            .iter()
            .map(|s| (s.key, &self.values[s.start..s.start + s.len]))
    }

    fn position(&self, key: &str) -> Option<usize> {
        // Linear search: an info holds a handful of keys, fewer than a hash would pay off for.
        self.slots.iter().position(|s| s.key == key)
    }
}

impl fmt::Debug for Info {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_map().entries(self.iter()).finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn set_get_replace() {
        let mut info = Info::new();
        assert_eq!(info.get("a"), None);
        info.set("a", 1.0);
        info.set_slice("b", &[2.0, 3.0]);
        info.set("c", 4.0);
        assert_eq!(info.len(), 3);
        assert_eq!(info.get("a"), Some(1.0));
        assert_eq!(info.get("b"), None, "an array is not a scalar");
        assert_eq!(info.get_slice("b"), Some(&[2.0, 3.0][..]));
        // Same length: in place.
        info.set("a", 5.0);
        assert_eq!(info.get("a"), Some(5.0));
        // Different length: moved to the end, the others keep their values.
        info.set_slice("b", &[6.0, 7.0, 8.0]);
        assert_eq!(info.get("c"), Some(4.0));
        assert_eq!(info.get_slice("b"), Some(&[6.0, 7.0, 8.0][..]));
        let keys: Vec<_> = info.iter().map(|(k, _)| k).collect();
        assert_eq!(keys, ["a", "c", "b"]);
        assert!(info.contains("c"));
        assert!(!info.contains("d"));
        assert_eq!(
            format!("{info:?}"),
            r#"{"a": [5.0], "c": [4.0], "b": [6.0, 7.0, 8.0]}"#
        );
    }

    #[test]
    fn clear_keeps_capacity() {
        let mut info = Info::with_capacity(2, 4);
        info.set("a", 1.0);
        info.set_slice("b", &[1.0, 2.0, 3.0]);
        let (cap_slots, cap_values) = (info.slots.capacity(), info.values.capacity());
        for step in 0..100 {
            info.clear();
            assert!(info.is_empty());
            info.set("a", f64::from(step));
            info.set_slice("b", &[1.0, 2.0, 3.0]);
        }
        assert_eq!(info.slots.capacity(), cap_slots);
        assert_eq!(info.values.capacity(), cap_values);
        assert_eq!(info.get("a"), Some(99.0));
    }
}
