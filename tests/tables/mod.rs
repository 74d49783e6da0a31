//! Shared by the tests that compare two sweeps' tables: the rows of a `table.md` as results,
//! without the `CPU s/run` column. CPU time is a measurement of the machine and moment a cell
//! ran (a local pool records it from each process's rusage, a Slurm task does not, and a
//! resumed cell adds its processes), not a result of the cell.

use std::path::Path;

/// The table rows of `dir/report/table.md`, each without its `CPU s/run` cell.
pub fn result_rows(dir: &Path) -> Vec<String> {
    let md = std::fs::read_to_string(dir.join("report/table.md")).unwrap();
    let rows: Vec<Vec<&str>> = md
        .lines()
        .filter(|l| l.starts_with("| "))
        .map(|l| l.trim_end_matches(" |").split(" | ").collect())
        .collect();
    let cpu = rows.first().and_then(|h| h.iter().position(|c| *c == "CPU s/run"));
    rows.into_iter()
        .map(|mut cells| {
            if let Some(i) = cpu {
                cells.remove(i);
            }
            cells.join(" | ") + " |"
        })
        .collect()
}
