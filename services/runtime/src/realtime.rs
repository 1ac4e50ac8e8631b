//! Real-time set-up where the machine permits it: SCHED_FIFO, mlockall, CPU pinning. Each step
//! that is refused (no privilege, no such CPU) is a warning, not an error: the stack still runs,
//! just without the guarantee.

use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
    set_thread_priority_and_policy, thread_native_id,
};

use crate::ProcessArgs;

/// Applies the real-time settings of `args`; returns the warnings for what was refused.
pub fn apply(args: &ProcessArgs) -> Vec<String> {
    let mut warnings = Vec::new();
    if let Some(cpu) = args.cpu {
        // SAFETY: a zeroed cpu_set_t is valid; CPU_SET and sched_setaffinity get valid pointers.
        let ok = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        };
        if !ok {
            warnings.push(format!(
                "cannot pin to CPU {cpu}: {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    if args.lock_memory {
        // SAFETY: plain syscall with flag arguments.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            warnings.push(format!(
                "cannot lock memory (mlockall): {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    if let Some(priority) = args.rt_priority {
        let result = ThreadPriorityValue::try_from(priority)
            .map_err(|e| format!("{e:?}"))
            .and_then(|value| {
                set_thread_priority_and_policy(
                    thread_native_id(),
                    ThreadPriority::Crossplatform(value),
                    ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
                )
                .map_err(|e| format!("{e:?}"))
            });
        if let Err(e) = result {
            warnings.push(format!("cannot set SCHED_FIFO priority {priority}: {e}"));
        }
    }
    warnings
}

/// A request to the kernel's PM QoS for a bounded CPU wake-up latency, held while it lives
/// (`/dev/cpu_dma_latency`, as cyclictest and real-time robot stacks do). With 0 an idle CPU
/// polls instead of halting: on this project's 2-CPU VM a process woke 45 µs after its sample
/// was published, 8 µs with it, and a lockstep trot ran at 8 × real time instead of 4.
pub struct CpuLatency {
    _file: std::fs::File,
}

impl CpuLatency {
    /// Asks for `us` µs of CPU wake-up latency at most; why not, if refused.
    pub fn request(us: u32) -> Result<Self, String> {
        use std::io::Write;
        let path = "/dev/cpu_dma_latency";
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(|e| format!("cannot open {path}: {e}"))?;
        // The kernel takes the value as a binary 32-bit integer, kept while the file is open.
        file.write_all(&(us as i32).to_ne_bytes())
            .map_err(|e| format!("cannot write {path}: {e}"))?;
        Ok(Self { _file: file })
    }
}
