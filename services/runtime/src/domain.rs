//! A run's domain: the iceoryx2 configuration whose file prefix isolates it, and its service
//! names.

use anyhow::{Context, Result};
use iceoryx2::config::Config;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use shm_types::ServiceNames;

/// The longest domain name. iceoryx2 names each listener's Unix socket
/// `/tmp/iceoryx2/iox2_qv_<domain>_<id>.event`, and a socket path holds at most 107 bytes: the
/// root folder (14), the prefix around the domain (9), the suffix (6) and the listener's id, a
/// u128 in decimal (up to 39 digits; 30–33 seen, growing with the ports a process has made)
/// leave 39. At 49 a run failed at its first listener (`ResourceCreationFailed`).
pub const MAX_DOMAIN_LEN: usize = 39;

/// The iceoryx2 world of one run.
#[derive(Clone, Debug)]
pub struct Domain {
    names: ServiceNames,
    config: Config,
}

impl Domain {
    /// The domain named `name` (letters, digits and `-` only: `_` separates the domain from the
    /// rest of its file names).
    pub fn new(name: &str) -> Result<Self> {
        if name.is_empty()
            || name.len() > MAX_DOMAIN_LEN
            || !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-')
        {
            anyhow::bail!(
                "domain `{name}`: use 1–{MAX_DOMAIN_LEN} letters, digits or `-` (it names files, \
                 services and iceoryx2's sockets, whose paths hold no more)"
            );
        }
        let names = ServiceNames::new(name);
        let mut config = Config::default();
        config.global.prefix = FileName::new(names.file_prefix().as_bytes())
            .map_err(|e| anyhow::anyhow!("domain `{name}`: not a valid file prefix: {e:?}"))?;
        // Dead nodes are the supervisor's to clean (before and after a run). A process that
        // cleans them itself on the way out can block on a dead node's resources, and must exit
        // at once when its supervisor dies.
        config.global.node.cleanup_dead_nodes_on_creation = false;
        config.global.node.cleanup_dead_nodes_on_destruction = false;
        Ok(Self { names, config })
    }

    pub fn names(&self) -> &ServiceNames {
        &self.names
    }

    pub fn config(&self) -> &Config {
        &self.config
    }

    /// A node of this domain for `process`; iceoryx2 turns SIGINT/SIGTERM into termination
    /// requests seen by the node's WaitSets.
    pub fn node(&self, process: &str) -> Result<Node<ipc::Service>> {
        let name = NodeName::new(&self.names.node_name(process))
            .map_err(|e| anyhow::anyhow!("node name for `{process}`: {e:?}"))?;
        NodeBuilder::new()
            .name(&name)
            .config(&self.config)
            .create::<ipc::Service>()
            .map_err(|e| anyhow::anyhow!("{e:?}"))
            .with_context(|| format!("creating the iceoryx2 node of `{process}`"))
    }

    /// Removes the resources of this domain's dead nodes (processes that died without cleaning
    /// up). Returns how many were removed.
    pub fn remove_dead_nodes(&self) -> usize {
        let mut removed = 0;
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Dead(view) = state
                && view.try_remove_stale_resources().is_ok()
            {
                removed += 1;
            }
            CallbackProgression::Continue
        });
        removed
    }

    /// Names of this domain's nodes that are alive.
    pub fn alive_nodes(&self) -> Vec<String> {
        let mut names = Vec::new();
        let _ = Node::<ipc::Service>::list(&self.config, |state| {
            if let NodeState::Alive(view) = state
                && let Some(details) = view.details().as_ref()
            {
                names.push(details.name().as_str().to_owned());
            }
            CallbackProgression::Continue
        });
        names
    }

    /// Removes the domain's global management segment once no node of it is left (iceoryx2
    /// creates one per prefix; without this every run would leave one behind).
    pub fn remove_global_segment(&self) -> Result<()> {
        // SAFETY: called by the supervisor after every process of the domain has exited.
        unsafe { iceoryx2::testing::remove_global_mgmt_segment::<ipc::Service>(&self.config) }
            .map_err(|e| anyhow::anyhow!("removing the domain's global iceoryx2 segment: {e:?}"))?;
        Ok(())
    }

    /// Files of this domain left in /dev/shm and in iceoryx2's root folder.
    pub fn leftover_files(&self) -> Vec<std::path::PathBuf> {
        let prefix = self.names.file_prefix();
        let root = self.config.global.root_path().to_string();
        let mut out = Vec::new();
        for dir in ["/dev/shm", root.as_str()] {
            collect_with_prefix(std::path::Path::new(dir), &prefix, &mut out);
        }
        out
    }
}

/// Prefix shared by the files of every domain of the stack.
const STACK_FILE_PREFIX: &str = "iox2_qv_";

/// Domains of earlier runs whose owner (the supervisor that claimed them) is dead and none of
/// whose nodes is alive: what a killed supervisor or a crashed test left behind. A run that is
/// starting or ending has a live owner and is never taken.
pub fn abandoned_domains() -> Vec<Domain> {
    let root = Config::default().global.root_path().to_string();
    let mut files = Vec::new();
    for dir in ["/dev/shm", root.as_str()] {
        collect_with_prefix(std::path::Path::new(dir), STACK_FILE_PREFIX, &mut files);
    }
    let mut names: Vec<String> = files
        .iter()
        .filter_map(|p| p.file_name()?.to_str().map(str::to_owned))
        .filter_map(|f| {
            // iox2_qv_<domain>_<rest>; a domain has no `_`.
            let rest = f.strip_prefix(STACK_FILE_PREFIX)?;
            Some(rest.split('_').next()?.to_owned())
        })
        .collect();
    names.sort();
    names.dedup();
    names
        .into_iter()
        .filter_map(|n| Domain::new(&n).ok())
        .filter(|d| d.owner_is_dead() && d.alive_nodes().is_empty())
        .collect()
}

/// Domains claimed by a supervisor that is alive: the runs going on now.
pub fn live_domains() -> Vec<String> {
    let mut out = Vec::new();
    collect_with_prefix(
        std::path::Path::new("/dev/shm"),
        STACK_FILE_PREFIX,
        &mut out,
    );
    let mut names: Vec<String> = out
        .iter()
        .filter_map(|p| p.file_name()?.to_str().map(str::to_owned))
        .filter_map(|f| {
            let rest = f.strip_prefix(STACK_FILE_PREFIX)?;
            rest.strip_suffix("_owner").map(str::to_owned)
        })
        .filter(|n| Domain::new(n).is_ok_and(|d| !d.owner_is_dead()))
        .collect();
    names.sort();
    names
}

impl Domain {
    fn owner_file(&self) -> std::path::PathBuf {
        std::path::Path::new("/dev/shm").join(format!("{}owner", self.names.file_prefix()))
    }

    /// Marks this process (the supervisor) as the domain's owner until [`Domain::release`]: the
    /// owner file is made anew (never through a link, owner-only). A domain whose owner is
    /// alive is refused: another run is going on in it.
    pub fn claim(&self) -> Result<()> {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        let path = self.owner_file();
        for _ in 0..2 {
            let made = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .mode(0o600)
                .custom_flags(libc::O_NOFOLLOW)
                .open(&path);
            match made {
                Ok(mut f) => {
                    f.write_all(std::process::id().to_string().as_bytes())
                        .with_context(|| format!("writing {}", path.display()))?;
                    // Nodes or files made before the claim are not this run's.
                    return self.ensure_untouched().inspect_err(|_| self.release());
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    self.ensure_free()?;
                    // An owner that died, or a file that names none: an abandoned domain.
                    std::fs::remove_file(&path)
                        .with_context(|| format!("removing the stale {}", path.display()))?;
                }
                Err(e) => return Err(e).with_context(|| format!("creating {}", path.display())),
            }
        }
        anyhow::bail!("{}: another process keeps making it", path.display())
    }

    /// Ok when the domain is free for a run: no supervisor runs in it now, no process holds a
    /// node of it (a stray one would hold the slots of the services it opened: each has only
    /// the publishers the graph needs), and none of its files, nor iceoryx2's folder, is
    /// another user's (a file planted there would be trusted by every process of the run).
    pub fn ensure_free(&self) -> Result<()> {
        let domain = self.names.domain();
        if let Some(pid) = self.owner().filter(|_| !self.owner_is_dead()) {
            anyhow::bail!(
                "domain `{domain}` is in use: the supervisor {pid} runs in it (pick another --domain, or stop that run first)"
            );
        }
        self.ensure_untouched()
    }

    /// Ok when no process holds a node of the domain and none of its files is another user's.
    fn ensure_untouched(&self) -> Result<()> {
        let domain = self.names.domain();
        let alive = self.alive_nodes();
        if !alive.is_empty() {
            anyhow::bail!(
                "domain `{domain}` is in use: processes of no run hold its nodes {} (end them, or pick another --domain)",
                alive.join(", ")
            );
        }
        let root = self.config.global.root_path().to_string();
        let mut checked = vec![std::path::PathBuf::from(root.trim_end_matches('/'))];
        checked.extend(self.leftover_files());
        for f in checked {
            if let Some(uid) = foreign_owner(&f) {
                anyhow::bail!(
                    "domain `{domain}`: {} belongs to the user {uid}, not to this one: refused (a file of a run must be its own; remove it, or pick another --domain)",
                    f.display()
                );
            }
        }
        Ok(())
    }

    /// Gives the domain up (its last step, after the clean-up).
    pub fn release(&self) {
        let _ = std::fs::remove_file(self.owner_file());
    }

    /// The pid the owner file names (read without following a link, without blocking on a
    /// FIFO, at most a few bytes).
    fn owner(&self) -> Option<libc::pid_t> {
        read_small(&self.owner_file())?.trim().parse().ok()
    }

    /// The live supervisor that owns the domain (`supervisor ctl`'s readers trust the ports of
    /// its descendants, as the stack's own do).
    pub fn owner_pid(&self) -> Option<u32> {
        match self.owner_is_dead() {
            true => None,
            false => self.owner().and_then(|p| u32::try_from(p).ok()),
        }
    }

    /// Whether the domain was claimed by a process that no longer exists, or its owner file
    /// names none (a domain's files without a readable owner are what a dead run left: a
    /// supervisor claims its domain before it makes any file of it).
    fn owner_is_dead(&self) -> bool {
        let Some(pid) = self.owner() else {
            return true;
        };
        // SAFETY: signal 0 only checks whether the process exists.
        pid <= 0
            || ((unsafe { libc::kill(pid, 0) } != 0)
                && std::io::Error::last_os_error().raw_os_error() == Some(libc::ESRCH))
    }

    /// Makes the domain's global management segment owner-only. iceoryx2 creates it readable
    /// and writable by every user (a stranger who wrote 16 bytes into it broke every later
    /// node creation of the run); the run's processes are all of this user. Refused when the
    /// file is another user's.
    pub fn restrict_global_segment(&self) -> Result<()> {
        for f in self.leftover_files() {
            let is_global = f
                .file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with(".global_mgmt"));
            if !is_global {
                continue;
            }
            let c = std::ffi::CString::new(f.as_os_str().as_encoded_bytes())?;
            // SAFETY: open/fstat/fchmod/close on a path we own the string of; O_NOFOLLOW and
            // O_NONBLOCK: never through a link, never blocked by a FIFO planted there.
            unsafe {
                let fd = libc::open(
                    c.as_ptr(),
                    libc::O_RDONLY | libc::O_NOFOLLOW | libc::O_NONBLOCK,
                );
                if fd < 0 {
                    return Err(std::io::Error::last_os_error())
                        .with_context(|| format!("opening {}", f.display()));
                }
                let mut st: libc::stat = std::mem::zeroed();
                let ok = libc::fstat(fd, &mut st) == 0;
                let mine = ok
                    && st.st_uid == libc::geteuid()
                    && (st.st_mode & libc::S_IFMT) == libc::S_IFREG;
                let chmod = mine && libc::fchmod(fd, 0o600) == 0;
                libc::close(fd);
                if !mine {
                    anyhow::bail!(
                        "{} is not this user's own file: refused (another user made it)",
                        f.display()
                    );
                }
                if !chmod {
                    return Err(std::io::Error::last_os_error())
                        .with_context(|| format!("making {} owner-only", f.display()));
                }
            }
        }
        Ok(())
    }

    /// Removes everything an abandoned domain left: its dead nodes' resources, its global
    /// segment, and any remaining file of its prefix. Returns the files removed by the last step.
    pub fn remove_abandoned(&self) -> usize {
        self.remove_dead_nodes();
        let _ = self.remove_global_segment();
        let mut removed = 0;
        for f in self.leftover_files() {
            let ok = if f.is_dir() {
                std::fs::remove_dir_all(&f).is_ok()
            } else {
                std::fs::remove_file(&f).is_ok()
            };
            removed += usize::from(ok);
        }
        removed
    }
}

/// The owner of `path` when it is neither this user nor root (root's files are trusted by
/// every user: it could write any of them anyway). A missing path has none; a link counts as
/// its own owner's.
fn foreign_owner(path: &std::path::Path) -> Option<u32> {
    use std::os::unix::fs::MetadataExt;
    let uid = std::fs::symlink_metadata(path).ok()?.uid();
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    (uid != me && uid != 0).then_some(uid)
}

/// How deep a scan of /dev/shm or iceoryx2's folder goes (iceoryx2 nests two levels).
const SCAN_DEPTH: usize = 4;

fn collect_with_prefix(dir: &std::path::Path, prefix: &str, out: &mut Vec<std::path::PathBuf>) {
    collect_below(dir, prefix, out, SCAN_DEPTH);
}

/// Files and folders named `prefix…` under `dir`, `depth` levels down at most. Links are never
/// followed (any user can make a loop of them under /dev/shm).
fn collect_below(
    dir: &std::path::Path,
    prefix: &str,
    out: &mut Vec<std::path::PathBuf>,
    depth: usize,
) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Ok(kind) = entry.file_type() else {
            continue;
        };
        if name.starts_with(prefix) && !kind.is_symlink() {
            out.push(entry.path());
        } else if kind.is_dir() && depth > 1 {
            collect_below(&entry.path(), prefix, out, depth - 1);
        }
    }
}

/// The text of a small regular file: read without following a link and without blocking (a
/// FIFO is no file), at most 64 bytes.
fn read_small(path: &std::path::Path) -> Option<String> {
    config_io::read_regular(path, 64, libc::O_NOFOLLOW).ok()
}
