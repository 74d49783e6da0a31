//! Reading the tables pushbench writes with real parsers, for tests: Markdown tables with
//! pulldown-cmark (GitHub's table extension, as GitHub and most viewers render them) and CSV with
//! the `csv` crate (RFC 4180). Shared by report's and eval's tests (eval includes this file by
//! path), so both are checked by one definition of "parses".
//!
//! A GFM parser is forgiving: a header whose cell count differs from the delimiter row's is not a
//! table at all, a body row with too many cells loses the extra ones, one with too few is padded.
//! [`markdown_tables`] turns each of these into a panic naming the line, so a test fails instead.

#![allow(dead_code)]

use std::ops::Range;

use pulldown_cmark::{Event, Options, Parser, Tag, TagEnd};

/// One Markdown table as the parser read it: cell texts as rendered (escapes resolved, markup
/// stripped, code spans' content kept).
#[derive(Debug)]
pub struct MarkdownTable {
    /// Header cells.
    pub header: Vec<String>,
    /// Cells of the delimiter row (`| --- | --- |`).
    pub delimiter_cells: usize,
    /// Body rows.
    pub rows: Vec<Vec<String>>,
}

impl MarkdownTable {
    /// The cell in `column` (a header text) of `row`.
    pub fn cell(&self, row: usize, column: &str) -> &str {
        let i = self.header.iter().position(|h| h == column).unwrap_or_else(|| {
            panic!("no column {column:?} in {:?}", self.header);
        });
        &self.rows[row][i]
    }
}

/// Every table of `md`, in order. Panics (naming the source line) when a line that starts with
/// `|` is not part of a parsed table, when a row had cells dropped or padded, or when the header,
/// the delimiter row and a body row disagree on the number of cells.
pub fn markdown_tables(md: &str) -> Vec<MarkdownTable> {
    let mut tables = Vec::new();
    let mut table_spans: Vec<Range<usize>> = Vec::new();
    let mut current: Option<MarkdownTable> = None;
    let mut row: Vec<String> = Vec::new();
    let mut row_span = 0..0;
    let mut last_cell_end = 0;
    let mut cell: Option<String> = None;
    for (event, span) in Parser::new_ext(md, Options::ENABLE_TABLES).into_offset_iter() {
        match event {
            Event::Start(Tag::Table(alignments)) => {
                table_spans.push(span);
                current = Some(MarkdownTable {
                    header: Vec::new(),
                    delimiter_cells: alignments.len(),
                    rows: Vec::new(),
                });
            }
            Event::Start(Tag::TableHead | Tag::TableRow) => {
                row.clear();
                row_span = span;
                last_cell_end = row_span.start;
            }
            Event::Start(Tag::TableCell) => {
                let line = &md[row_span.clone()];
                assert!(!span.is_empty(), "a row with fewer cells than the header (padded): {line:?}");
                last_cell_end = span.end;
                cell = Some(String::new());
            }
            Event::Text(t) | Event::Code(t) => {
                if let Some(c) = cell.as_mut() {
                    c.push_str(&t);
                }
            }
            Event::End(TagEnd::TableCell) => row.push(cell.take().expect("a cell was open")),
            Event::End(end @ (TagEnd::TableHead | TagEnd::TableRow)) => {
                let rest = md[last_cell_end..row_span.end].trim();
                let line = &md[row_span.clone()];
                assert!(rest.is_empty() || rest == "|", "cells dropped ({rest:?} left over) in {line:?}");
                let t = current.as_mut().expect("a table is open");
                if end == TagEnd::TableHead {
                    t.header = std::mem::take(&mut row);
                } else {
                    t.rows.push(std::mem::take(&mut row));
                }
            }
            Event::End(TagEnd::Table) => {
                let t = current.take().expect("a table is open");
                assert_eq!(t.header.len(), t.delimiter_cells, "header vs delimiter row: {:?}", t.header);
                for r in &t.rows {
                    assert_eq!(r.len(), t.header.len(), "row {r:?} vs header {:?}", t.header);
                }
                tables.push(t);
            }
            _ => {}
        }
    }
    // Every line that looks like a table row must have been read as one.
    let mut at = 0;
    for line in md.split_inclusive('\n') {
        if line.trim_start().starts_with('|') {
            assert!(
                table_spans.iter().any(|s| s.start <= at && at + line.len() <= s.end),
                "a table line that no table holds (header and delimiter disagree?): {line:?}"
            );
        }
        at += line.len();
    }
    tables
}

/// The header and the records of a CSV text, read strictly: every record must have as many
/// fields as the header (the reader refuses otherwise).
pub fn csv_records(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut reader = csv::ReaderBuilder::new().has_headers(true).flexible(false).from_reader(text.as_bytes());
    let header: Vec<String> = reader.headers().expect("a CSV header").iter().map(String::from).collect();
    let rows: Vec<Vec<String>> = reader
        .records()
        .map(|r| r.unwrap_or_else(|e| panic!("CSV record: {e}")).iter().map(String::from).collect())
        .collect();
    for r in &rows {
        assert_eq!(r.len(), header.len(), "record {r:?} vs header {header:?}");
    }
    (header, rows)
}

/// The field `column` of `record`.
pub fn csv_field<'a>(header: &[String], record: &'a [String], column: &str) -> &'a str {
    let i = header.iter().position(|h| h == column).unwrap_or_else(|| panic!("no column {column:?}"));
    &record[i]
}

#[test]
fn the_table_checker_can_fail() {
    let ok = "| a | b |\n| --- | --- |\n| x\\|y | 2 |\n";
    let t = markdown_tables(ok);
    assert_eq!((t.len(), t[0].cell(0, "a")), (1, "x|y"));
    for bad in [
        "| a | |b| |\n| --- | --- |\n| 1 | 2 |\n",
        "| a | b |\n| --- | --- |\n| 1 | 2 | 3 |\n",
        "| a | b |\n| --- | --- |\n| 1 |\n",
    ] {
        assert!(std::panic::catch_unwind(|| markdown_tables(bad)).is_err(), "{bad} passed");
    }
    assert!(std::panic::catch_unwind(|| csv_records("a,b\n1,2,3\n")).is_err());
    let (h, r) = csv_records("a,b\n\"x, \"\"y\"\"\",2\n");
    assert_eq!(csv_field(&h, &r[0], "a"), "x, \"y\"");
}
