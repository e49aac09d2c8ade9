//! The `[record]` section: how often the scene is logged and how the MCAP chunks are packed.
//!
//! None of these change what an episode computes, only what its log holds, so
//! `Config::results_hash` leaves the section out.

use serde::{Deserialize, Serialize};

use crate::check::{Check, config_section, require};

config_section! {
    /// The `[record]` section.
    #[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    pub struct RecordConfig {
        /// Steps between two `/scene` updates (the first and the last step are always logged);
        /// 1 = every step (10 Hz of simulated time at dt = 0.1 s). `/state` is logged every step
        /// whatever this is, so the totals can always be recomputed. Default (1 update per simulated second).
        pub scene_every: usize = 10,
        /// zstd level of the chunks, in [1, 19]; 1 is fastest, 3 is zstd's default.
        pub zstd_level: u32 = 1,
        /// Target uncompressed size of one chunk, in KiB: a run killed mid-episode loses at most
        /// the chunk being written.
        pub chunk_kib: u64 = 256,
        /// Fsync every finished log before its rename (on a background thread). The default:
        /// the rename alone already keeps a killed run's finished logs whole; fsync only adds safety
        /// against a crash of the machine, and costs about 15% of an episode's time here.
        pub fsync: bool = false,
    }
}

impl RecordConfig {
    /// The first value outside its range (keys inside `[record]`).
    pub fn check(&self) -> Check {
        let every = self.scene_every;
        require((1..=10_000_000).contains(&every), "scene_every", every, "in [1, 10000000]")?;
        require((1..=19).contains(&self.zstd_level), "zstd_level", self.zstd_level, "in [1, 19]")?;
        require((4..=65_536).contains(&self.chunk_kib), "chunk_kib", self.chunk_kib, "in [4, 65536]")
    }

    /// Whether a `/scene` update is logged after step `step` of an episode of `steps` steps
    /// (step 0 is the state before the first step).
    pub fn scene_due(&self, step: usize, steps: usize) -> bool {
        step.is_multiple_of(self.scene_every.max(1)) || step >= steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_their_own_check() {
        assert_eq!(RecordConfig::default().check(), Ok(()));
    }

    #[test]
    fn out_of_range_values_name_their_key() {
        let bad = RecordConfig { scene_every: 0, ..RecordConfig::default() };
        assert_eq!(bad.check().unwrap_err().key, "scene_every");
        let bad = RecordConfig { zstd_level: 0, ..RecordConfig::default() };
        assert_eq!(bad.check().unwrap_err().key, "zstd_level");
        let bad = RecordConfig { chunk_kib: 1, ..RecordConfig::default() };
        assert_eq!(bad.check().unwrap_err().key, "chunk_kib");
    }

    #[test]
    fn scene_is_due_on_multiples_and_on_the_last_step() {
        let c = RecordConfig { scene_every: 4, ..RecordConfig::default() };
        let due: Vec<usize> = (0..=10).filter(|&s| c.scene_due(s, 10)).collect();
        assert_eq!(due, vec![0, 4, 8, 10]);
    }
}
