//! `pushbench audit FILE.mcap`: read an audit log (also one cut short by a crash) and answer
//! questions about it: a summary per condition, the worst TD errors, one episode step by step,
//! the episodes trapped in a repeating tail (`--traps`), or a verification that every record's
//! target and TD error follow from its own fields.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;

#[derive(Args, Debug)]
pub struct AuditArgs {
    /// The audit log (audit.mcap from `pushbench eval`).
    pub file: PathBuf,
    /// List the N transitions with the largest |TD error|, with all their fields.
    #[arg(long)]
    pub worst: Option<usize>,
    /// Print one episode step by step.
    #[arg(long)]
    pub episode: Option<u64>,
    /// List episodes that hit the time limit repeating one action (`hold`, a push into a wall)
    /// or two actions back and forth for their last N steps or more (default 10): traps of a
    /// deterministic greedy policy.
    #[arg(long, value_name = "N", num_args = 0..=1, default_missing_value = "10")]
    pub traps: Option<usize>,
    /// Recompute every record's bootstrap, target_y and td_error from its own fields; exit 1
    /// if any record disagrees.
    #[arg(long)]
    pub verify: bool,
}

pub fn run(args: &AuditArgs) -> Result<()> {
    let file = audit::read_audit(&args.file)?;
    eprintln!("{}: {}", args.file.display(), file.completeness);
    let records = &file.transitions;
    if let Some(n) = args.worst {
        println!("{}", audit::render_records(&audit::worst(records, n)));
    }
    if let Some(id) = args.episode {
        let steps = audit::episode(records, id);
        if steps.is_empty() {
            bail!("{} has no episode {id}", args.file.display());
        }
        println!("{}", audit::render_records(&steps));
    }
    if let Some(min_steps) = args.traps {
        print!("{}", audit::render_traps(records, &audit::traps(records, min_steps)));
    }
    if args.verify {
        let report = audit::verify(records);
        println!("{report}");
        if !report.ok() {
            bail!(
                "{} record(s) of {} disagree with their own fields",
                report.failures.len(),
                args.file.display()
            );
        }
    }
    if args.worst.is_none() && args.episode.is_none() && args.traps.is_none() && !args.verify {
        println!("{}", audit::render_summary(&audit::summary(records)));
    }
    Ok(())
}
