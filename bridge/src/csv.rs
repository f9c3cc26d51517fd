//! CSV logs: a header row naming the columns, then one row per record.
//!
//! Each configured signal column is converted from its unit to the model's (see
//! [`ColumnSpec::scale`]) and, if listed, negated. An empty cell means "no new value" (the
//! signal keeps its held value until it goes stale), so logs that merge sources at different
//! rates work; `nan` is passed through as NaN. Time comes from a time column (any start,
//! non-decreasing) or from a fixed row rate. Lines that are empty or start with `#` are
//! skipped. Fields may be double-quoted (`"a,b"`, `""` for a quote). Every error names the
//! file, the line and (where there is one) the column.

use std::fmt;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use crate::signal::{Negate, Signal, Update, Updates};
use crate::timeline::{Event, EventSource};

/// A unit a column can be recorded in, with its name and its factor to the model's unit.
macro_rules! units {
    ($(#[$doc:meta])* $name:ident { $($(#[$vdoc:meta])* $variant:ident = $text:literal => $scale:expr),+ $(,)? }) => {
        $(#[$doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum $name {
            $($(#[$vdoc])* $variant),+
        }
        impl $name {
            /// The names it parses from (`--…-unit`).
            pub const NAMES: &'static [&'static str] = &[$($text),+];

            /// Factor from this unit to the model's unit.
            pub fn scale(self) -> f64 {
                match self { $($name::$variant => $scale),+ }
            }
        }
        impl core::str::FromStr for $name {
            type Err = pushsense_shared::UnknownName;
            fn from_str(s: &str) -> Result<Self, Self::Err> {
                pushsense_shared::by_name(s, Self::NAMES, &[$($name::$variant),+])
            }
        }
    };
}

units!(
    /// Unit of a current column (model: A).
    CurrentUnit {
        /// Amperes.
        A = "A" => 1.0,
        /// Milliamperes.
        MilliA = "mA" => 1e-3,
    }
);
units!(
    /// Unit of a voltage column (model: V).
    VoltageUnit {
        /// Volts.
        V = "V" => 1.0,
        /// Millivolts.
        MilliV = "mV" => 1e-3,
    }
);
/// Unit of a speed column (model: mechanical rpm).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpeedUnit {
    /// Revolutions per minute (mechanical).
    Rpm,
    /// Revolutions per second.
    RevPerS,
    /// Radians per second.
    RadPerS,
    /// Electrical rpm (VESC Tool's `erpm`): mechanical rpm × pole pairs.
    Erpm,
}

impl SpeedUnit {
    /// The names it parses from (`--speed-unit`).
    pub const NAMES: &'static [&'static str] = &["rpm", "rev/s", "rad/s", "erpm"];

    /// Factor from this unit to mechanical rpm; electrical rpm needs the motor's pole pairs
    /// (and only it takes them), so a log in erpm can never be read as rpm silently.
    pub fn scale(self, pole_pairs: Option<f64>) -> Result<f64, PolePairsError> {
        match (self, pole_pairs) {
            (SpeedUnit::Erpm, None) => Err(PolePairsError::Missing),
            (SpeedUnit::Erpm, Some(p)) if !(p.is_finite() && p >= 1.0) => {
                Err(PolePairsError::Invalid(p))
            }
            (SpeedUnit::Erpm, Some(p)) => Ok(1.0 / p),
            (_, Some(_)) => Err(PolePairsError::NotElectrical),
            (SpeedUnit::Rpm, None) => Ok(1.0),
            (SpeedUnit::RevPerS, None) => Ok(60.0),
            (SpeedUnit::RadPerS, None) => Ok(60.0 / core::f64::consts::TAU),
        }
    }
}

impl core::str::FromStr for SpeedUnit {
    type Err = pushsense_shared::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        use SpeedUnit::*;
        pushsense_shared::by_name(s, Self::NAMES, &[Rpm, RevPerS, RadPerS, Erpm])
    }
}

/// Why a speed unit's pole pairs were refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PolePairsError {
    /// Electrical rpm without the motor's pole pairs.
    Missing,
    /// Pole pairs given for a mechanical unit.
    NotElectrical,
    /// Not a number ≥ 1.
    Invalid(f64),
}

impl fmt::Display for PolePairsError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PolePairsError::Missing => write!(
                f,
                "--speed-unit erpm is electrical rpm: give the motor's --pole-pairs (mechanical \
                 rpm = erpm / pole pairs)"
            ),
            PolePairsError::NotElectrical => {
                write!(f, "--pole-pairs is for --speed-unit erpm (electrical rpm)")
            }
            PolePairsError::Invalid(p) => {
                write!(f, "--pole-pairs {p} must be a number of at least 1")
            }
        }
    }
}

impl core::error::Error for PolePairsError {}
units!(
    /// Unit of a force column (truth: N).
    ForceUnit {
        /// Newtons.
        N = "N" => 1.0,
        /// Kilogram-force (a load cell calibrated in kg).
        Kgf = "kgf" => 9.806_65,
        /// Pound-force.
        Lbf = "lbf" => 4.448_221_615_260_5,
    }
);
units!(
    /// Unit of the time column.
    TimeUnit {
        /// Seconds.
        S = "s" => 1e9,
        /// Milliseconds.
        Ms = "ms" => 1e6,
        /// Microseconds.
        Us = "us" => 1e3,
        /// Nanoseconds.
        Ns = "ns" => 1.0,
    }
);

/// One signal column.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnSpec {
    /// The signal it holds.
    pub signal: Signal,
    /// Its header name.
    pub name: String,
    /// Factor to the model's unit.
    pub scale: f64,
    /// `true`: a missing column is an error; `false` (a default name): the signal is then
    /// not provided.
    pub required: bool,
}

/// Where row times come from.
#[derive(Debug, Clone, PartialEq)]
pub enum TimeBase {
    /// A column of timestamps.
    Column {
        /// Header name.
        name: String,
        /// Its unit.
        unit: TimeUnit,
    },
    /// Rows at a fixed rate, Hz.
    Rate(f64),
}

/// How to read a CSV log.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvOptions {
    /// Signal columns.
    pub columns: Vec<ColumnSpec>,
    /// Row times.
    pub time: TimeBase,
    /// Field separator (`,` by default).
    pub delimiter: char,
    /// Signals to negate.
    pub negate: Negate,
}

/// What is wrong.
#[derive(Debug)]
pub enum CsvErrorKind {
    /// The file could not be opened or read.
    Io(std::io::Error),
    /// The file has no header row.
    NoHeader,
    /// A named column is not in the header.
    MissingColumn {
        /// The header's columns.
        available: Vec<String>,
    },
    /// The header names a column twice.
    DuplicateColumn,
    /// None of the signal columns is in the header.
    NoSignalColumn {
        /// The header's columns.
        available: Vec<String>,
    },
    /// A row has a different number of fields than the header.
    FieldCount {
        /// Header fields.
        expected: usize,
        /// This row's.
        found: usize,
    },
    /// A quoted field is not closed.
    Quote,
    /// A cell is not a number.
    Number(String),
    /// The time cell is empty, NaN or infinite.
    Time(String),
    /// The time is earlier than the previous row's.
    TimeBackwards,
    /// `--rate` is not a positive finite number.
    Rate(f64),
}

/// A CSV error with its place.
#[derive(Debug)]
pub struct CsvError {
    /// The file.
    pub path: PathBuf,
    /// 1-based line, 0 for the file as a whole.
    pub line: usize,
    /// The column, if the error is in one.
    pub column: Option<String>,
    /// What is wrong.
    pub kind: CsvErrorKind,
}

impl fmt::Display for CsvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.path.display())?;
        if self.line > 0 {
            write!(f, ", line {}", self.line)?;
        }
        if let Some(c) = &self.column {
            write!(f, ", column '{c}'")?;
        }
        f.write_str(": ")?;
        match &self.kind {
            CsvErrorKind::Io(e) => write!(f, "{e}"),
            CsvErrorKind::NoHeader => f.write_str("no header row"),
            CsvErrorKind::MissingColumn { available } => {
                write!(f, "not in the header (columns: {})", available.join(", "))
            }
            CsvErrorKind::DuplicateColumn => f.write_str("the header names it twice"),
            CsvErrorKind::NoSignalColumn { available } => write!(
                f,
                "none of the signal columns is in the header (columns: {}); name them with \
                 --current-col, --voltage-col, --speed-col, --motor-current-col",
                available.join(", ")
            ),
            CsvErrorKind::FieldCount { expected, found } => {
                write!(f, "{found} fields, the header has {expected}")
            }
            CsvErrorKind::Quote => f.write_str("a quoted field is not closed"),
            CsvErrorKind::Number(text) => write!(f, "'{text}' is not a number"),
            CsvErrorKind::Time(text) => write!(f, "'{text}' is not a finite time"),
            CsvErrorKind::TimeBackwards => f.write_str("time goes backwards"),
            CsvErrorKind::Rate(r) => write!(f, "--rate {r} must be a positive number"),
        }
    }
}

impl core::error::Error for CsvError {
    fn source(&self) -> Option<&(dyn core::error::Error + 'static)> {
        match &self.kind {
            CsvErrorKind::Io(e) => Some(e),
            _ => None,
        }
    }
}

/// Splits `line` at `delimiter` into `out` (trimmed; quotes removed). `Err` on an open quote.
fn split_fields(line: &str, delimiter: char, out: &mut Vec<String>) -> Result<(), ()> {
    out.clear();
    let mut field = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    let mut was_quoted = false;
    while let Some(c) = chars.next() {
        if quoted {
            match c {
                '"' if chars.peek() == Some(&'"') => {
                    chars.next();
                    field.push('"');
                }
                '"' => quoted = false,
                c => field.push(c),
            }
        } else if c == '"' && field.trim().is_empty() {
            field.clear();
            quoted = true;
            was_quoted = true;
        } else if c == delimiter {
            out.push(finish(&mut field, was_quoted));
            was_quoted = false;
        } else {
            field.push(c);
        }
    }
    if quoted {
        return Err(());
    }
    out.push(finish(&mut field, was_quoted));
    Ok(())
}

fn finish(field: &mut String, quoted: bool) -> String {
    let f = core::mem::take(field);
    if quoted { f } else { f.trim().to_owned() }
}

/// A column's position and conversion.
#[derive(Debug, Clone)]
struct Mapped {
    signal: Signal,
    name: String,
    index: usize,
    scale: f64,
}

/// A CSV log as [`Event`]s.
#[derive(Debug)]
pub struct CsvSource {
    path: PathBuf,
    options: CsvOptions,
    lines: std::io::Lines<BufReader<File>>,
    line: usize,
    header_len: usize,
    mapped: Vec<Mapped>,
    time_index: Option<usize>,
    first_time: Option<f64>,
    last_t_ns: u64,
    pass_rows: u64,
    fields: Vec<String>,
}

impl CsvSource {
    /// Opens `path` and reads its header.
    pub fn open(path: &Path, options: CsvOptions) -> Result<Self, CsvError> {
        let fail = |kind| CsvError {
            path: path.to_owned(),
            line: 0,
            column: None,
            kind,
        };
        if let TimeBase::Rate(r) = options.time
            && !(r.is_finite() && r > 0.0)
        {
            return Err(fail(CsvErrorKind::Rate(r)));
        }
        let file = File::open(path).map_err(|e| fail(CsvErrorKind::Io(e)))?;
        let mut source = Self {
            path: path.to_owned(),
            options,
            lines: BufReader::new(file).lines(),
            line: 0,
            header_len: 0,
            mapped: Vec::new(),
            time_index: None,
            first_time: None,
            last_t_ns: 0,
            pass_rows: 0,
            fields: Vec::new(),
        };
        source.read_header()?;
        Ok(source)
    }

    /// The signals the file provides (its mapped columns), with their column names.
    pub fn provided(&self) -> impl Iterator<Item = (Signal, &str)> {
        self.mapped.iter().map(|m| (m.signal, m.name.as_str()))
    }

    /// Reads the whole file once, so that a bad row is reported before anything is
    /// published, then rewinds; returns the number of data rows.
    pub fn check_all(&mut self) -> Result<u64, CsvError> {
        while self.next_event()?.is_some() {}
        let rows = self.pass_rows;
        self.rewind()?;
        Ok(rows)
    }

    fn error(&self, column: Option<&str>, kind: CsvErrorKind) -> CsvError {
        CsvError {
            path: self.path.clone(),
            line: self.line,
            column: column.map(str::to_owned),
            kind,
        }
    }

    /// Reads the next non-blank, non-comment line into `self.fields`; `false` at the end.
    fn next_record(&mut self) -> Result<bool, CsvError> {
        loop {
            let Some(line) = self.lines.next() else {
                return Ok(false);
            };
            self.line += 1;
            let line = line.map_err(|e| self.error(None, CsvErrorKind::Io(e)))?;
            let text = line.trim();
            if text.is_empty() || text.starts_with('#') {
                continue;
            }
            let mut fields = core::mem::take(&mut self.fields);
            let split = split_fields(text, self.options.delimiter, &mut fields);
            self.fields = fields;
            split.map_err(|()| self.error(None, CsvErrorKind::Quote))?;
            return Ok(true);
        }
    }

    fn read_header(&mut self) -> Result<(), CsvError> {
        if !self.next_record()? {
            return Err(CsvError {
                line: 0,
                ..self.error(None, CsvErrorKind::NoHeader)
            });
        }
        let header = self.fields.clone();
        for (k, name) in header.iter().enumerate() {
            if header[..k].contains(name) {
                return Err(self.error(Some(name), CsvErrorKind::DuplicateColumn));
            }
        }
        let missing = |name: &str| {
            self.error(
                Some(name),
                CsvErrorKind::MissingColumn {
                    available: header.clone(),
                },
            )
        };
        let find = |name: &str| header.iter().position(|h| h == name);
        let mut mapped = Vec::new();
        for spec in &self.options.columns {
            match find(&spec.name) {
                Some(index) => mapped.push(Mapped {
                    signal: spec.signal,
                    name: spec.name.clone(),
                    index,
                    scale: spec.scale,
                }),
                None if spec.required => return Err(missing(&spec.name)),
                None => {}
            }
        }
        if !mapped.iter().any(|m| m.signal != Signal::Force) {
            return Err(self.error(
                None,
                CsvErrorKind::NoSignalColumn {
                    available: header.clone(),
                },
            ));
        }
        let time_index = match &self.options.time {
            TimeBase::Column { name, .. } => Some(find(name).ok_or_else(|| missing(name))?),
            TimeBase::Rate(_) => None,
        };
        self.time_index = time_index;
        self.header_len = header.len();
        self.mapped = mapped;
        Ok(())
    }

    fn row_time_ns(&self) -> Result<u64, CsvError> {
        match (&self.options.time, self.time_index) {
            (TimeBase::Column { unit, name }, Some(index)) => {
                let text = &self.fields[index];
                let t = text
                    .parse::<f64>()
                    .ok()
                    .filter(|t| t.is_finite())
                    .ok_or_else(|| self.error(Some(name), CsvErrorKind::Time(text.clone())))?;
                let rel = ((t - self.first_time.unwrap_or(t)) * unit.scale()).round();
                if rel < 0.0 || (rel as u64) < self.last_t_ns {
                    return Err(self.error(Some(name), CsvErrorKind::TimeBackwards));
                }
                Ok(rel as u64)
            }
            (TimeBase::Rate(hz), _) => Ok((self.pass_rows as f64 * 1e9 / hz).round() as u64),
            (TimeBase::Column { .. }, None) => unreachable!("read_header maps the time column"),
        }
    }
}

impl EventSource for CsvSource {
    type Error = CsvError;

    fn next_event(&mut self) -> Result<Option<Event>, CsvError> {
        if !self.next_record()? {
            return Ok(None);
        }
        if self.fields.len() != self.header_len {
            return Err(self.error(
                None,
                CsvErrorKind::FieldCount {
                    expected: self.header_len,
                    found: self.fields.len(),
                },
            ));
        }
        let t_ns = self.row_time_ns()?;
        if self.first_time.is_none()
            && let (TimeBase::Column { .. }, Some(index)) = (&self.options.time, self.time_index)
        {
            // row_time_ns checked that it parses.
            self.first_time = self.fields[index].parse().ok();
        }
        let mut updates = Updates::default();
        for m in &self.mapped {
            let text = &self.fields[m.index];
            if text.is_empty() {
                continue;
            }
            let value: f64 = text
                .parse()
                .map_err(|_| self.error(Some(&m.name), CsvErrorKind::Number(text.clone())))?;
            let update = self
                .options
                .negate
                .apply(Update::Value(m.signal, (value * m.scale) as f32));
            // At most one column per signal kind fits: MAX_UPDATES > Signal::ALL.len().
            let _ = updates.push(update);
        }
        self.last_t_ns = t_ns;
        self.pass_rows += 1;
        Ok(Some(Event { t_ns, updates }))
    }

    fn rewind(&mut self) -> Result<(), CsvError> {
        let file = File::open(&self.path).map_err(|e| CsvError {
            path: self.path.clone(),
            line: 0,
            column: None,
            kind: CsvErrorKind::Io(e),
        })?;
        self.lines = BufReader::new(file).lines();
        self.line = 0;
        self.first_time = None;
        self.last_t_ns = 0;
        self.pass_rows = 0;
        self.read_header()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signal::SignalSet;

    #[test]
    fn units_parse_by_name_and_erpm_needs_the_pole_pairs() {
        assert_eq!("erpm".parse::<SpeedUnit>(), Ok(SpeedUnit::Erpm));
        assert_eq!("mA".parse::<CurrentUnit>(), Ok(CurrentUnit::MilliA));
        assert!(
            "rpm/s"
                .parse::<SpeedUnit>()
                .unwrap_err()
                .to_string()
                .contains("erpm")
        );
        // A VESC Tool log at 7 pole pairs: 7000 erpm is 1000 mechanical rpm.
        let scale = SpeedUnit::Erpm.scale(Some(7.0)).unwrap();
        assert!((7000.0 * scale - 1000.0).abs() < 1e-9);
        assert_eq!(SpeedUnit::Erpm.scale(None), Err(PolePairsError::Missing));
        assert_eq!(
            SpeedUnit::Erpm.scale(Some(0.5)),
            Err(PolePairsError::Invalid(0.5))
        );
        assert_eq!(
            SpeedUnit::Rpm.scale(Some(7.0)),
            Err(PolePairsError::NotElectrical)
        );
        assert_eq!(SpeedUnit::RevPerS.scale(None), Ok(60.0));
        assert!(PolePairsError::Missing.to_string().contains("--pole-pairs"));
    }

    fn spec(signal: Signal, name: &str, scale: f64, required: bool) -> ColumnSpec {
        ColumnSpec {
            signal,
            name: name.into(),
            scale,
            required,
        }
    }

    fn options(time: TimeBase) -> CsvOptions {
        CsvOptions {
            columns: vec![
                spec(Signal::DcCurrent, "i", 1e-3, true),
                spec(Signal::DcVoltage, "v", 1.0, true),
                spec(Signal::Speed, "speed_rpm", 1.0, false),
                spec(Signal::Force, "f", 1.0, true),
            ],
            time,
            delimiter: ',',
            negate: Negate(SignalSet::EMPTY),
        }
    }

    fn file(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("bridge-csv-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    fn events(path: &Path, o: CsvOptions) -> Result<Vec<Event>, CsvError> {
        let mut s = CsvSource::open(path, o)?;
        let mut out = Vec::new();
        while let Some(e) = s.next_event()? {
            out.push(e);
        }
        Ok(out)
    }

    fn time_col() -> TimeBase {
        TimeBase::Column {
            name: "t".into(),
            unit: TimeUnit::Ms,
        }
    }

    #[test]
    fn reads_units_times_blanks_quotes_and_comments() {
        let p = file(
            "ok.csv",
            "# recorded on robot 3\n\"t\",i,v,f,extra\n10,1500,24.0,\"5\",x\n\n11.5,,24.5,nan,\"a,b\"\n",
        );
        let mut o = options(time_col());
        o.negate = Negate(SignalSet::of(&[Signal::DcVoltage]));
        let ev = events(&p, o).unwrap();
        assert_eq!(ev.len(), 2);
        assert_eq!(ev[0].t_ns, 0);
        assert_eq!(ev[1].t_ns, 1_500_000, "1.5 ms after the first row");
        assert_eq!(
            ev[0].updates.as_slice(),
            [
                Update::Value(Signal::DcCurrent, 1.5),
                Update::Value(Signal::DcVoltage, -24.0),
                Update::Value(Signal::Force, 5.0)
            ]
        );
        // The empty current cell is no update; nan passes through.
        let u = ev[1].updates.as_slice();
        assert_eq!(u.len(), 2);
        assert_eq!(u[0], Update::Value(Signal::DcVoltage, -24.5));
        assert!(matches!(u[1], Update::Value(Signal::Force, f) if f.is_nan()));
    }

    #[test]
    fn fixed_rate_times_rows() {
        let p = file("rate.csv", "i,v,f\n1,2,3\n1,2,3\n1,2,3\n");
        let ev = events(&p, options(TimeBase::Rate(500.0))).unwrap();
        let t: Vec<u64> = ev.iter().map(|e| e.t_ns).collect();
        assert_eq!(t, [0, 2_000_000, 4_000_000]);
    }

    fn err(name: &str, text: &str, time: TimeBase) -> String {
        let p = file(name, text);
        events(&p, options(time)).unwrap_err().to_string()
    }

    #[test]
    fn errors_name_the_file_line_and_column() {
        let e = err("num.csv", "t,i,v,f\n0,1,2,3\n1,1,2x,3\n", time_col());
        assert!(
            e.ends_with("num.csv, line 3, column 'v': '2x' is not a number"),
            "{e}"
        );
        let e = err("miss.csv", "t,i,f\n", time_col());
        assert!(
            e.ends_with("miss.csv, line 1, column 'v': not in the header (columns: t, i, f)"),
            "{e}"
        );
        let e = err("count.csv", "t,i,v,f\n0,1,2\n", time_col());
        assert!(e.ends_with("line 2: 3 fields, the header has 4"), "{e}");
        let e = err("back.csv", "t,i,v,f\n5,1,2,3\n4,1,2,3\n", time_col());
        assert!(
            e.ends_with("line 3, column 't': time goes backwards"),
            "{e}"
        );
        let e = err("time.csv", "t,i,v,f\n,1,2,3\n", time_col());
        assert!(
            e.ends_with("line 2, column 't': '' is not a finite time"),
            "{e}"
        );
        let e = err("quote.csv", "t,i,v,f\n0,\"1,2,3\n", time_col());
        assert!(e.ends_with("line 2: a quoted field is not closed"), "{e}");
        let e = err("dup.csv", "t,i,v,v,f\n", time_col());
        assert!(
            e.ends_with("line 1, column 'v': the header names it twice"),
            "{e}"
        );
        let e = err("empty.csv", "\n# only a comment\n", time_col());
        assert!(e.ends_with("empty.csv: no header row"), "{e}");
        let e = err("rate.csv", "i,v,f\n", TimeBase::Rate(0.0));
        assert!(e.ends_with("--rate 0 must be a positive number"), "{e}");
        let p = file("nosig.csv", "t,f\n");
        let mut o = options(time_col());
        o.columns
            .retain(|c| !c.required || c.signal == Signal::Force);
        let e = CsvSource::open(&p, o).unwrap_err().to_string();
        assert!(e.contains("none of the signal columns"), "{e}");
    }

    #[test]
    fn check_all_finds_a_late_bad_row_and_rewinds() {
        let p = file("late.csv", "t,i,v,f\n0,1,2,3\n1,1,2,3\n2,1,x,3\n");
        let mut s = CsvSource::open(&p, options(time_col())).unwrap();
        let e = s.check_all().unwrap_err().to_string();
        assert!(
            e.ends_with("line 4, column 'v': 'x' is not a number"),
            "{e}"
        );
        let p = file("good.csv", "t,i,v,f\n0,1,2,3\n1,1,2,3\n");
        let mut s = CsvSource::open(&p, options(time_col())).unwrap();
        assert_eq!(s.check_all().unwrap(), 2);
        assert_eq!(s.next_event().unwrap().unwrap().t_ns, 0, "rewound");
    }

    #[test]
    fn rewind_reads_the_file_again() {
        let p = file("again.csv", "t,i,v,f\n100,1,2,3\n101,1,2,3\n");
        let mut s = CsvSource::open(&p, options(time_col())).unwrap();
        while s.next_event().unwrap().is_some() {}
        s.rewind().unwrap();
        assert_eq!(s.next_event().unwrap().unwrap().t_ns, 0);
        assert_eq!(
            s.provided().collect::<Vec<_>>(),
            [
                (Signal::DcCurrent, "i"),
                (Signal::DcVoltage, "v"),
                (Signal::Force, "f")
            ]
        );
    }

    #[test]
    fn units_convert_to_the_model_units() {
        assert_eq!(SpeedUnit::RevPerS.scale(None), Ok(60.0));
        assert!(
            (SpeedUnit::RadPerS.scale(None).unwrap() * core::f64::consts::TAU - 60.0).abs() < 1e-12
        );
        assert_eq!(ForceUnit::Kgf.scale(), 9.806_65);
        assert_eq!(TimeUnit::Us.scale(), 1e3);
        assert_eq!(CurrentUnit::MilliA.scale(), 1e-3);
    }
}
