//! The CSV files of a run folder, typed: a [`Row`] type names its columns once
//! ([`Row::COLUMNS`]) and both writes and reads them, so the writer (`wac train`) and the
//! readers (`wac report`, `wac experiment --merge`) cannot disagree on a column's name.
//!
//! A row is written field by field in column order ([`RowWriter`], with each field's number
//! format) and read back the same way ([`RowReader`]). A reader finds columns by name in the
//! file's header, so extra columns and another order are fine; a missing column is a one-line
//! error naming the file and every missing column. Columns marked optional
//! ([`Column::optional`]) may be missing (files written by hand or by tools need only the
//! columns the readers use); they read as `None`.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::marker::PhantomData;
use std::path::Path;

use crate::error::{Error, Result};
use crate::fsio::{self, CsvLog};

/// One column of a CSV file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Column {
    /// Its name in the header.
    pub name: &'static str,
    /// A reader accepts a file without it (the field reads as `None`).
    pub optional: bool,
}

impl Column {
    /// A column every file must have.
    pub const fn required(name: &'static str) -> Column {
        Column {
            name,
            optional: false,
        }
    }
    /// A column a reader does without.
    pub const fn optional(name: &'static str) -> Column {
        Column {
            name,
            optional: true,
        }
    }
}

/// A row type of one CSV file of the run folder.
pub trait Row: Sized {
    /// The file's name in the run folder.
    const FILE: &'static str;
    /// The columns, in the order they are written.
    const COLUMNS: &'static [Column];
    /// Write the fields, one call per column, in [`Row::COLUMNS`] order.
    fn write(&self, w: &mut RowWriter);
    /// Read the fields, one call per column, in [`Row::COLUMNS`] order.
    fn read(r: &mut RowReader<'_>) -> Result<Self>;

    /// The header line.
    fn header() -> String {
        let names: Vec<&str> = Self::COLUMNS.iter().map(|c| c.name).collect();
        names.join(",")
    }

    /// The row as one CSV line (no newline).
    fn line(&self) -> String {
        let mut w = RowWriter::default();
        self.write(&mut w);
        debug_assert_eq!(
            w.fields,
            Self::COLUMNS.len(),
            "{}: a row writes every column",
            Self::FILE
        );
        w.line
    }
}

/// Writes one row's fields, each in its number format.
#[derive(Debug, Default)]
pub struct RowWriter {
    line: String,
    fields: usize,
}

impl RowWriter {
    fn sep(&mut self) {
        if self.fields > 0 {
            self.line.push(',');
        }
        self.fields += 1;
    }
    /// A whole number.
    pub fn int(&mut self, x: impl Into<u64>) {
        self.sep();
        let _ = write!(self.line, "{}", x.into());
    }
    /// A number with `digits` decimals.
    pub fn fixed(&mut self, x: f64, digits: usize) {
        self.sep();
        let _ = write!(self.line, "{x:.digits$}");
    }
    /// A number in scientific notation with `digits` decimals (`1.234560e-3`).
    pub fn sci(&mut self, x: f64, digits: usize) {
        self.sep();
        let _ = write!(self.line, "{x:.digits$e}");
    }
    /// A flag as 0 or 1.
    pub fn flag(&mut self, b: bool) {
        self.sep();
        self.line.push(if b { '1' } else { '0' });
    }
    /// An optional number with `digits` decimals; empty when `None`.
    pub fn opt_fixed(&mut self, x: Option<f64>, digits: usize) {
        match x {
            Some(x) => self.fixed(x, digits),
            None => self.sep(),
        }
    }
    /// An optional flag as 0 or 1; empty when `None`.
    pub fn opt_flag(&mut self, b: Option<bool>) {
        match b {
            Some(b) => self.flag(b),
            None => self.sep(),
        }
    }
}

/// Reads one row's fields, in column order, from a file's header and line.
pub struct RowReader<'a> {
    file: &'a str,
    line: usize,
    fields: &'a [String],
    /// The file's index of each of the row type's columns (`None`: an optional column the file
    /// lacks).
    index: &'a [Option<usize>],
    columns: &'static [Column],
    next: usize,
}

impl<'a> RowReader<'a> {
    fn take(&mut self) -> (Column, Option<&'a str>) {
        let col = self.columns[self.next];
        let at = self.index[self.next];
        self.next += 1;
        let fields: &'a [String] = self.fields;
        (col, at.map(|i| fields.get(i).map_or("", |f| f.trim())))
    }

    fn bad(&self, col: Column, raw: &str, what: &str) -> Error {
        Error::Input(format!(
            "{}:{}: column `{}`: `{}` {what}",
            self.file,
            self.line,
            col.name,
            crate::error::quoted(raw)
        ))
    }

    /// The next column's value.
    pub fn get<T: std::str::FromStr>(&mut self) -> Result<T> {
        let (col, raw) = self.take();
        let raw = raw.unwrap_or("");
        raw.parse()
            .map_err(|_| self.bad(col, raw, "is not a valid value"))
    }

    /// The next column's value; `None` if the column is missing or the field empty.
    pub fn opt<T: std::str::FromStr>(&mut self) -> Result<Option<T>> {
        let (col, raw) = self.take();
        match raw {
            None | Some("") => Ok(None),
            Some(raw) => raw
                .parse()
                .map(Some)
                .map_err(|_| self.bad(col, raw, "is not a valid value")),
        }
    }

    /// The next column as a flag: 0/1 or true/false.
    pub fn flag(&mut self) -> Result<bool> {
        let (col, raw) = self.take();
        let raw = raw.unwrap_or("");
        parse_flag(raw).ok_or_else(|| self.bad(col, raw, "is not 0/1 or true/false"))
    }

    /// The next column as an optional flag.
    pub fn opt_flag(&mut self) -> Result<Option<bool>> {
        let (col, raw) = self.take();
        match raw {
            None | Some("") => Ok(None),
            Some(raw) => parse_flag(raw)
                .map(Some)
                .ok_or_else(|| self.bad(col, raw, "is not 0/1 or true/false")),
        }
    }
}

fn parse_flag(raw: &str) -> Option<bool> {
    match raw {
        "1" | "true" | "True" => Some(true),
        "0" | "false" | "False" => Some(false),
        _ => None,
    }
}

/// Read every row of `text` (a file named `file` in messages) as `R`.
pub fn parse_rows<R: Row>(text: &str, file: &str) -> Result<Vec<R>> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(Error::Input(format!(
            "{file}: empty file, expected a header row"
        )));
    };
    let found: HashMap<&str, usize> = header
        .split(',')
        .enumerate()
        .map(|(i, c)| (c.trim(), i))
        .collect();
    let missing: Vec<String> = R::COLUMNS
        .iter()
        .filter(|c| !c.optional && !found.contains_key(c.name))
        .map(|c| format!("`{}`", c.name))
        .collect();
    if !missing.is_empty() {
        let mut known: Vec<&str> = found.keys().copied().collect();
        known.sort_unstable();
        return Err(Error::Input(format!(
            "{file}: missing column {} (columns: {})",
            missing.join(", "),
            known.join(", ")
        )));
    }
    let index: Vec<Option<usize>> = R::COLUMNS
        .iter()
        .map(|c| found.get(c.name).copied())
        .collect();
    lines
        .map(|(i, l)| {
            let fields: Vec<String> = l.split(',').map(String::from).collect();
            let mut r = RowReader {
                file,
                line: i + 1,
                fields: &fields,
                index: &index,
                columns: R::COLUMNS,
                next: 0,
            };
            R::read(&mut r)
        })
        .collect()
}

/// Read every row of the file at `path` as `R`.
pub fn read_rows<R: Row>(path: &Path) -> Result<Vec<R>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_rows(&text, &path.display().to_string())
}

/// An open CSV log of rows of `R`, each row flushed as it is written.
pub struct Log<R> {
    csv: CsvLog,
    row: PhantomData<fn(&R)>,
}

impl<R: Row> Log<R> {
    /// Create (truncate) the file in `dir` and write the header.
    pub fn create(dir: &Path) -> Result<Self> {
        Ok(Log {
            csv: CsvLog::create(&dir.join(R::FILE), &R::header())?,
            row: PhantomData,
        })
    }

    /// Reopen the file in `dir` to continue a run from a checkpoint that saw it `len` bytes
    /// long: what was written after the checkpoint (rows, or part of one) is cut off first.
    pub fn resume(dir: &Path, len: u64) -> Result<Self> {
        let path = dir.join(R::FILE);
        fsio::truncate_to(&path, len)?;
        Ok(Log {
            csv: CsvLog::append(&path)?,
            row: PhantomData,
        })
    }

    /// Bytes in the file.
    pub fn len(&self) -> u64 {
        self.csv.len()
    }

    /// True when nothing was written, not even a header.
    pub fn is_empty(&self) -> bool {
        self.csv.is_empty()
    }

    /// Append one row.
    pub fn push(&mut self, row: &R) -> Result<()> {
        self.csv.row(&row.line())
    }

    /// Flush and sync to disk.
    pub fn sync(&mut self) -> Result<()> {
        self.csv.sync()
    }
}
