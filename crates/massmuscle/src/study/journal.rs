//! The journal of a sweep folder (`results.jsonl`): a header line naming
//! the hash of the spec it belongs to, then one JSON record per finished
//! point, appended as each point ends.
//!
//! Reading it is forgiving and loud: a line that is not a record of this
//! spec (garbage, a duplicate, a torn last line left by a kill) is
//! reported with its line number and skipped, and only its point runs
//! again; every other record is kept. On completion the journal is
//! rewritten (atomically) as the header and one record per point, in
//! spec order.

use super::point::PointResult;
use super::spec::{value_text, SweepSpec};
use crate::error::Error;
use crate::output::write_atomic;
use std::io::{BufRead, Read, Write};
use std::path::Path;

/// The key of the journal's header line.
const HEADER_KEY: &str = "massmuscle_journal";

/// Whether `line` is a journal's header line (not a result record).
pub fn is_header(line: &str) -> bool {
    matches!(serde_json::from_str(line), Ok(serde_json::Value::Object(map)) if map.contains_key(HEADER_KEY))
}

/// The spec hash of the journal at `path` (from its header line, if it has
/// one) and whether it holds anything beside the header. A missing file
/// is an empty journal.
pub fn header(path: &Path) -> Result<(Option<String>, bool), Error> {
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((None, false)),
        Err(e) => return Err(Error::io(path, e)),
    };
    let size = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut first = String::new();
    let read = std::io::BufReader::new(file)
        .take(64 * 1024)
        .read_line(&mut first)
        .map_err(|e| Error::io(path, e))?;
    if !is_header(first.trim_end()) {
        return Ok((None, size > 0));
    }
    let hash = serde_json::from_str::<serde_json::Value>(&first)
        .ok()
        .and_then(|v| {
            v.get("spec_hash")
                .and_then(|h| h.as_str())
                .map(str::to_string)
        });
    Ok((hash, size > read as u64))
}

/// A record's journal line: the result and the hash of the spec it is a
/// point of, so a line copied from another spec's journal (same swept
/// keys, another fixed key) is told apart.
pub fn record_line(r: &PointResult, hash: &str) -> String {
    let mut v = serde_json::to_value(r).expect("JSON of plain values");
    if let serde_json::Value::Object(map) = &mut v {
        map.insert("spec_hash".into(), hash.into());
    }
    v.to_string() + "\n"
}

/// The spec hash a record line carries (lines written before records
/// carried it have none).
pub fn record_hash(line: &str) -> Option<String> {
    serde_json::from_str::<serde_json::Value>(line)
        .ok()?
        .get("spec_hash")?
        .as_str()
        .map(str::to_string)
}

fn header_line(hash: &str) -> String {
    serde_json::json!({ HEADER_KEY: 1, "spec_hash": hash }).to_string() + "\n"
}

/// What was found in a journal.
#[derive(Debug, Default)]
pub struct Journal {
    /// The record of each point, in spec order (`None`: still to run).
    pub done: Vec<Option<PointResult>>,
    /// The spec hash of the header line, if the journal has one (journals
    /// written before headers existed have none).
    pub hash: Option<String>,
    /// Lines skipped, each with its line number and why.
    pub notes: Vec<String>,
}

/// Reads the journal at `path` (a missing file is an empty journal). A
/// torn last line is cut off the file so that appending can go on.
pub fn load(path: &Path, spec: &SweepSpec) -> Result<Journal, Error> {
    let mut journal = Journal {
        done: vec![None; spec.points.len()],
        ..Default::default()
    };
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(journal),
        Err(e) => return Err(Error::io(path, e)),
    };
    let name = path.display();
    let own_hash = super::spec::spec_hash(spec);
    let mut first_seen = vec![0usize; spec.points.len()];
    let mut reader = std::io::BufReader::new(file);
    let mut bytes = Vec::new();
    let mut offset = 0u64;
    let mut number = 0usize;
    loop {
        bytes.clear();
        let n = reader
            .read_until(b'\n', &mut bytes)
            .map_err(|e| Error::io(path, e))?;
        if n == 0 {
            break;
        }
        number += 1;
        if bytes.last() != Some(&b'\n') {
            journal.notes.push(format!(
                "{name} line {number}: an incomplete last record (a run was stopped while writing it); dropped, its point runs again"
            ));
            let f = std::fs::OpenOptions::new()
                .write(true)
                .open(path)
                .map_err(|e| Error::io(path, e))?;
            f.set_len(offset).map_err(|e| Error::io(path, e))?;
            break;
        }
        offset += n as u64;
        let Ok(text) = std::str::from_utf8(&bytes) else {
            journal
                .notes
                .push(format!("{name} line {number}: not UTF-8 text; skipped"));
            continue;
        };
        if number == 1 && is_header(text) {
            journal.hash = serde_json::from_str::<serde_json::Value>(text)
                .ok()
                .and_then(|v| {
                    v.get("spec_hash")
                        .and_then(|h| h.as_str())
                        .map(str::to_string)
                });
            continue;
        }
        if let Some(h) = record_hash(text).filter(|h| *h != own_hash) {
            journal.notes.push(format!(
                "{name} line {number}: a result of another spec ({h}, this one is {own_hash}); skipped"
            ));
            continue;
        }
        let record = match serde_json::from_str::<PointResult>(text) {
            Ok(r) => r,
            Err(_) => {
                journal.notes.push(format!(
                    "{name} line {number}: not a result record; skipped"
                ));
                continue;
            }
        };
        let Some(point) = spec.points.get(record.index) else {
            journal.notes.push(format!(
                "{name} line {number}: a result of point {} of a spec with {} points; skipped",
                record.index,
                spec.points.len()
            ));
            continue;
        };
        let same_point = record.coordinates.len() == point.coordinates.len()
            && record
                .coordinates
                .iter()
                .zip(&point.coordinates)
                .all(|((k, v), (pk, pv))| k == pk && *v == value_text(pv));
        if !same_point {
            journal.notes.push(format!(
                "{name} line {number}: a result whose values are not those of point {} of this spec; skipped",
                record.index
            ));
            continue;
        }
        if first_seen[record.index] != 0 {
            journal.notes.push(format!(
                "{name} line {number}: a second result of point {} (the first is on line {}); skipped",
                record.index, first_seen[record.index]
            ));
            continue;
        }
        first_seen[record.index] = number;
        let index = record.index;
        journal.done[index] = Some(record);
    }
    Ok(journal)
}

/// Opens the journal for appending, writing the header first if the file
/// is new or empty.
pub fn open_for_append(path: &Path, hash: &str) -> Result<std::fs::File, Error> {
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    let empty = file.metadata().map_err(|e| Error::io(path, e))?.len() == 0;
    if empty {
        file.write_all(header_line(hash).as_bytes())
            .and_then(|_| file.flush())
            .map_err(|e| Error::io(path, e))?;
    }
    Ok(file)
}

/// Rewrites the journal as the header and `results` (every point, in
/// spec order), atomically: a kill leaves the old journal or the new.
pub fn compact(path: &Path, hash: &str, results: &[PointResult]) -> Result<(), Error> {
    let mut text = header_line(hash);
    for r in results {
        text.push_str(&record_line(r, hash));
    }
    write_atomic(path, text.as_bytes())
}
