//! The CPU a run or a benchmark ran on, named the way `lscpu` names it, with the widest vector
//! instructions the matrix kernels pick on it: two CPUs of one model name can differ there, and
//! the kernels they pick round differently in the last bit and run at different speeds, so a
//! timing or a bit-for-bit comparison means something only beside this.

/// `lscpu`'s model name and the vector instructions `gemm` uses, e.g. "AMD EPYC, AVX-512":
/// its AVX-512 kernels where the CPU has `avx512f`, else its FMA ones (the AVX2 generation).
pub fn cpu() -> String {
    let model = model_name().unwrap_or_else(|| std::env::consts::ARCH.to_string());
    match vector_instructions() {
        Some(isa) => format!("{model}, {isa}"),
        None => model,
    }
}

/// The first `model name` of /proc/cpuinfo (Linux on x86; absent elsewhere).
fn model_name() -> Option<String> {
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    model_name_in(&cpuinfo)
}

fn model_name_in(cpuinfo: &str) -> Option<String> {
    cpuinfo
        .lines()
        .filter_map(|line| line.split_once(':'))
        .find(|(key, _)| key.trim() == "model name")
        .map(|(_, value)| value.trim().to_string())
        .filter(|name| !name.is_empty())
}

#[cfg(target_arch = "x86_64")]
fn vector_instructions() -> Option<&'static str> {
    Some(if std::arch::is_x86_feature_detected!("avx512f") {
        "AVX-512"
    } else if std::arch::is_x86_feature_detected!("fma") {
        "AVX2"
    } else {
        "without FMA"
    })
}

#[cfg(not(target_arch = "x86_64"))]
fn vector_instructions() -> Option<&'static str> {
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_model_name_is_the_first_processors() {
        let cpuinfo = "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC\nflags\t\t: fpu\n\nprocessor\t: 1\nmodel name\t: Other\n";
        assert_eq!(model_name_in(cpuinfo).as_deref(), Some("AMD EPYC"));
    }

    #[test]
    fn a_cpuinfo_without_a_model_name_gives_none() {
        assert_eq!(model_name_in("processor\t: 0\nmodel name\t:  \n"), None);
        assert_eq!(model_name_in(""), None);
    }

    #[test]
    fn the_description_names_the_instructions_on_x86() {
        let cpu = cpu();
        assert!(!cpu.is_empty());
        if cfg!(target_arch = "x86_64") {
            assert!(
                ["AVX-512", "AVX2", "without FMA"]
                    .iter()
                    .any(|isa| cpu.ends_with(isa)),
                "{cpu}"
            );
        }
    }
}
