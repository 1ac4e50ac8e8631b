//! `supervisor repair RUN.mcap`: the record of a run whose supervisor was killed (or whose disk
//! filled) ends without its summary and footer, maybe inside a chunk. The messages up to the
//! last complete chunk are read linearly and written again as a whole, indexed MCAP file
//! beside it (`RUN.repaired.mcap`); the original is left as it is.

use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

/// What a repair kept.
pub struct Repaired {
    pub out: PathBuf,
    pub messages: u64,
    /// Why reading stopped before the file's end (none: it was whole).
    pub stopped_by: Option<String>,
}

/// Repairs `path` into `out` (default `<stem>.repaired.mcap` beside it).
pub fn repair(path: &Path, out: Option<&Path>) -> Result<Repaired> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let out = out.map_or_else(|| path.with_extension("repaired.mcap"), Path::to_owned);
    let file =
        std::fs::File::create(&out).with_context(|| format!("creating {}", out.display()))?;
    let mut writer = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .profile("")
        .create(BufWriter::new(file))
        .with_context(|| format!("starting {}", out.display()))?;
    let options = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);
    let stream = mcap::MessageStream::new_with_options(&bytes, options)
        .with_context(|| format!("{}: not an MCAP file", path.display()))?;
    let mut messages = 0;
    let mut stopped_by = None;
    for m in stream {
        match m {
            Ok(m) => {
                writer
                    .write(&m)
                    .with_context(|| format!("writing {}", out.display()))?;
                messages += 1;
            }
            Err(e) => {
                stopped_by = Some(e.to_string());
                break;
            }
        }
    }
    writer
        .finish()
        .with_context(|| format!("finishing {}", out.display()))?;
    Ok(Repaired {
        out,
        messages,
        stopped_by,
    })
}

/// The command: prints what was kept.
pub fn main(path: &Path, out: Option<&Path>) -> Result<()> {
    let r = repair(path, out)?;
    match &r.stopped_by {
        Some(why) => println!(
            "{}: {} messages up to the last complete record ({why}); written to {}",
            path.display(),
            r.messages,
            r.out.display()
        ),
        None => println!(
            "{}: whole, {} messages; written again to {}",
            path.display(),
            r.messages,
            r.out.display()
        ),
    }
    Ok(())
}
