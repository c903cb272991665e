//! What made a run's numbers: the build (commit, profile), the CPU and the instructions the
//! kernels used, and the thread count — recorded in every run's `summary.json`, since the same
//! seed gives the same bits only on the same build, kernel mode and thread count.

use serde::{Deserialize, Serialize};

/// The build and machine a run's numbers come from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// `git` commit of the sources the binary was built from (`-dirty` with uncommitted
    /// changes), `unknown` outside a checkout.
    pub commit: String,
    /// Cargo profile of the build (`release`, `optimized`, `debug`, …).
    pub profile: String,
    /// The CPU's model name.
    pub cpu: String,
    /// The dense kernels' instruction set (`avx512`, `avx2`, `generic`; see
    /// `autodiff::kernels::KernelMode`).
    pub simd: String,
    /// `native` or `portable` (`BATTLE_KERNELS`).
    pub kernels: String,
    /// Threads of the rayon pool.
    pub threads: usize,
}

impl Provenance {
    /// This process's.
    pub fn current() -> Self {
        let kernels = match autodiff::kernels::kernel_mode() {
            autodiff::kernels::KernelMode::Native => "native",
            autodiff::kernels::KernelMode::Portable => "portable",
        };
        Provenance {
            commit: env!("BATTLE_BUILD_COMMIT").to_owned(),
            profile: env!("BATTLE_BUILD_PROFILE").to_owned(),
            cpu: cpu_model(),
            simd: autodiff::kernels::simd_level().to_owned(),
            kernels: kernels.to_owned(),
            threads: rayon::current_num_threads(),
        }
    }
}

/// The `model name` of `/proc/cpuinfo` (`unknown` where there is none).
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_owned())
        })
        .unwrap_or_else(|| "unknown".to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn provenance_names_the_build_the_cpu_and_the_threads() {
        let p = Provenance::current();
        assert!(!p.commit.is_empty() && !p.profile.is_empty() && !p.cpu.is_empty());
        assert!(
            ["avx512", "avx2", "generic"].contains(&p.simd.as_str()),
            "{p:?}"
        );
        assert_eq!(p.threads, rayon::current_num_threads());
        let json = serde_json::to_value(&p).unwrap();
        assert!(json["commit"].is_string() && json["threads"].is_number());
    }
}
