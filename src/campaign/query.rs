//! `settle query`: the user's SQL, read-only (the engine is the boundary), rows printed as
//! they come.

use std::process::ExitCode;

use anyhow::Result;
use clap::ValueEnum;

use crate::db::{open_read_only, runtime};

/// Output format of `settle query`.
#[derive(Clone, Copy, ValueEnum)]
pub enum Format {
    /// Aligned text table.
    Table,
    /// CSV with a header.
    Csv,
    /// JSON array of objects.
    Json,
}

/// `settle query SQL`.
#[derive(clap::Args)]
pub struct QueryArgs {
    /// A read-only SQL statement.
    pub sql: String,
    #[command(flatten)]
    pub db: crate::db::DbArg,
    /// Output format.
    #[arg(long, value_enum, default_value = "table")]
    pub format: Format,
    /// At most this many rows (0: all of them, streamed). Rows are streamed, never held;
    /// when the limit cuts the rows, stderr says so.
    #[arg(long, default_value_t = 10_000)]
    pub limit: u64,
}

pub fn query(args: QueryArgs) -> Result<ExitCode> {
    runtime()?.block_on(async {
        let store = open_read_only(&args.db).await?;
        let limit = (args.limit > 0).then_some(args.limit);
        let out = std::cell::RefCell::new(QueryOut::new(args.format));
        let end = store
            .query_each(&args.sql, limit, |names| out.borrow_mut().columns(names), |row| out.borrow_mut().row(row))
            .await;
        out.borrow_mut().finish();
        store.close().await;
        let end = end?;
        if end.truncated {
            eprintln!(
                "settle query: the first {} rows are shown and more match (--limit N for more, --limit 0 for all)",
                end.rows
            );
        }
        Ok(ExitCode::SUCCESS)
    })
}

/// `settle query`'s rows printed as they come: CSV and JSON row by row; the table's
/// column widths from its first 200 rows (held until then), later rows printed at once.
struct QueryOut {
    format: Format,
    names: Vec<String>,
    held: Vec<Vec<String>>,
    width: Option<Vec<usize>>,
    rows: u64,
}

impl QueryOut {
    const TABLE_SAMPLE: usize = 200;

    fn new(format: Format) -> QueryOut {
        QueryOut { format, names: Vec::new(), held: Vec::new(), width: None, rows: 0 }
    }

    fn cell(v: &serde_json::Value) -> String {
        match v {
            serde_json::Value::String(s) => s.clone(),
            serde_json::Value::Null => String::new(),
            other => other.to_string(),
        }
    }

    fn columns(&mut self, names: &[String]) {
        self.names = names.to_vec();
        match self.format {
            Format::Csv => println!("{}", names.join(",")),
            Format::Json => println!("["),
            Format::Table => {}
        }
    }

    fn row(&mut self, row: Vec<serde_json::Value>) {
        self.rows += 1;
        match self.format {
            Format::Json => {
                let obj: serde_json::Map<_, _> = self.names.iter().cloned().zip(row).collect();
                let sep = if self.rows > 1 { "," } else { " " };
                println!("{sep}{}", serde_json::Value::from(obj));
            }
            Format::Csv => {
                let cells: Vec<String> = row
                    .iter()
                    .map(|v| {
                        let s = Self::cell(v);
                        if s.contains([',', '"', '\n']) {
                            format!("\"{}\"", s.replace('"', "\"\""))
                        } else {
                            s
                        }
                    })
                    .collect();
                println!("{}", cells.join(","));
            }
            Format::Table => {
                let cells: Vec<String> = row.iter().map(Self::cell).collect();
                if self.width.is_some() {
                    self.table_line(&cells);
                } else {
                    self.held.push(cells);
                    if self.held.len() >= Self::TABLE_SAMPLE {
                        self.flush_table();
                    }
                }
            }
        }
    }

    fn table_line(&self, cells: &[String]) {
        let width = self.width.as_deref().unwrap_or_default();
        let line: Vec<String> = cells
            .iter()
            .enumerate()
            .map(|(i, c)| format!("{:w$}", c, w = width.get(i).copied().unwrap_or(0)))
            .collect();
        println!("{}", line.join("  "));
    }

    fn flush_table(&mut self) {
        let mut width: Vec<usize> = self.names.iter().map(|n| n.len()).collect();
        for r in &self.held {
            for (i, c) in r.iter().enumerate() {
                width[i] = width[i].max(c.len().min(60));
            }
        }
        self.width = Some(width);
        self.table_line(&self.names);
        for r in std::mem::take(&mut self.held) {
            self.table_line(&r);
        }
    }

    fn finish(&mut self) {
        match self.format {
            Format::Json if !self.names.is_empty() => println!("]"),
            Format::Table if self.width.is_none() && !self.names.is_empty() => self.flush_table(),
            _ => {}
        }
    }
}
