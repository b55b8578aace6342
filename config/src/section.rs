//! Reading one TOML table key by key: typed getters, checks that name the key by its dotted
//! path, and the refusal of every key nobody asked for, with a typo hint.

use std::collections::BTreeSet;

use crate::ConfigError;

/// Parses config text; `path` names the origin in errors.
pub fn parse_table(text: &str, path: &str) -> Result<toml::Table, ConfigError> {
    text.parse()
        .map_err(|e: toml::de::Error| ConfigError::Syntax {
            path: path.to_string(),
            reason: e.message().to_string(),
        })
}

/// A number for a message: plain when it reads well, else 4 significant digits in exponent
/// form, so a refusal of `1e300` never prints 300 digits. The rule of
/// `fuzzyloc_shm::short_number` (which this crate does not link: shm brings the IPC crates);
/// the daemon's tests check that the two agree.
pub fn short_number(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-3..1e6).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:.3e}")
    }
}

/// One line of `--print-config`: `key = value`, then its unit and meaning as a comment.
pub fn dump_key(out: &mut String, key: &str, value: &str, doc: &str) {
    let kv = format!("{key} = {value}");
    out.push_str(&format!("{kv:<36} # {doc}\n"));
}

/// The unit a human writes an angle quantity in, and its conversion to the core's radians.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Unit {
    /// Degrees → radians.
    Deg,
    /// Degrees per metre → radians per metre.
    DegPerM,
    /// Per degree turned → per radian turned.
    PerDeg,
    /// Degrees per degree turned = radians per radian turned (a ratio).
    DegPerDeg,
}

impl Unit {
    fn name(self) -> &'static str {
        match self {
            Unit::Deg => "degrees",
            Unit::DegPerM => "degrees per metre",
            Unit::PerDeg => "per degree turned",
            Unit::DegPerDeg => "degrees per degree turned",
        }
    }
    /// From the written value to the core's.
    fn to_core(self) -> fn(f64) -> f64 {
        match self {
            Unit::Deg | Unit::DegPerM => f64::to_radians,
            Unit::PerDeg => f64::to_degrees,
            Unit::DegPerDeg => |v| v,
        }
    }
    fn core_to_written(self) -> fn(f64) -> f64 {
        match self {
            Unit::Deg | Unit::DegPerM => f64::to_degrees,
            Unit::PerDeg => f64::to_radians,
            Unit::DegPerDeg => |v| v,
        }
    }
    /// The shortest decimal that reads back to exactly `core` (so `--print-config` parses
    /// back to the core's defaults bit for bit).
    pub(crate) fn show(self, core: f64) -> String {
        let written = self.core_to_written()(core);
        (0..17)
            .filter_map(|digits| format!("{written:.digits$e}").parse::<f64>().ok())
            .find(|v| self.to_core()(*v) == core)
            .map_or_else(|| format!("{written:?}"), |v| format!("{v:?}"))
    }
}

/// One TOML table being read; remembers which keys were used so leftovers can be refused.
pub struct Section<'a> {
    path: &'a str,
    prefix: &'static str,
    table: &'a toml::Table,
    used: BTreeSet<&'a str>,
    /// Every key asked for (present or not): the known keys, for typo hints.
    asked: Vec<&'a str>,
}

impl<'a> Section<'a> {
    /// The table `table` of the file `path`, at the dotted path `prefix` (`""` for the top
    /// level, `"grid.beams"` for `[grid.beams]`).
    pub fn new(path: &'a str, prefix: &'static str, table: &'a toml::Table) -> Self {
        Section {
            path,
            prefix,
            table,
            used: BTreeSet::new(),
            asked: Vec::new(),
        }
    }
    /// The file, as errors name it.
    pub fn path(&self) -> &'a str {
        self.path
    }
    fn key(&self, k: &str) -> String {
        if self.prefix.is_empty() {
            k.to_string()
        } else {
            format!("{}.{k}", self.prefix)
        }
    }
    fn get(&mut self, k: &'a str) -> Option<&'a toml::Value> {
        self.asked.push(k);
        let v = self.table.get(k);
        if v.is_some() {
            self.used.insert(k);
        }
        v
    }
    fn wrong(&self, k: &str, expected: &'static str, v: &toml::Value) -> ConfigError {
        ConfigError::WrongType {
            path: self.path.to_string(),
            key: self.key(k),
            expected,
            found: format!("{} `{v}`", v.type_str()),
        }
    }
    /// A key that no longer exists: refused with what replaced it.
    pub fn removed(&self, k: &str, replacement: &'static str) -> Result<(), ConfigError> {
        if self.table.contains_key(k) {
            return Err(ConfigError::Removed {
                path: self.path.to_string(),
                key: self.key(k),
                replacement,
            });
        }
        Ok(())
    }
    /// The error of the required key `k` being absent.
    pub fn missing(&self, k: &str) -> ConfigError {
        ConfigError::Missing {
            path: self.path.to_string(),
            key: self.key(k),
        }
    }
    /// The error of the key `k` holding a value it does not accept.
    pub fn invalid(&self, k: &str, reason: String) -> ConfigError {
        ConfigError::Invalid {
            path: self.path.to_string(),
            key: self.key(k),
            reason,
        }
    }
    /// `ok`, or the key `k` refused for `reason`.
    pub fn check(&self, ok: bool, k: &str, reason: &str) -> Result<(), ConfigError> {
        if ok {
            Ok(())
        } else {
            Err(self.invalid(k, reason.to_string()))
        }
    }
    /// `v` within `[lo, hi]`, or an error naming the key and the range (numbers kept short).
    pub fn check_range(&self, v: f64, lo: f64, hi: f64, k: &str) -> Result<(), ConfigError> {
        if v >= lo && v <= hi {
            Ok(())
        } else {
            Err(self.invalid(
                k,
                format!(
                    "must be in [{}, {}], got {}",
                    short_number(lo),
                    short_number(hi),
                    short_number(v)
                ),
            ))
        }
    }
    /// A finite number (an integer is taken as one).
    pub fn f64(&mut self, k: &'a str) -> Result<Option<f64>, ConfigError> {
        match self.get(k) {
            None => Ok(None),
            Some(toml::Value::Float(f)) if f.is_finite() => Ok(Some(*f)),
            Some(toml::Value::Integer(i)) => Ok(Some(*i as f64)),
            Some(v) => Err(self.wrong(k, "a finite number", v)),
        }
    }
    pub fn f32(&mut self, k: &'a str) -> Result<Option<f32>, ConfigError> {
        Ok(self.f64(k)?.map(|v| v as f32))
    }
    /// An angle written in degrees, returned in radians.
    pub fn deg(&mut self, k: &'a str) -> Result<Option<f64>, ConfigError> {
        Ok(self.f64(k)?.map(Unit::Deg.to_core()))
    }
    /// An angle per metre written in degrees per metre, returned in radians per metre.
    pub(crate) fn deg_per_m(&mut self, k: &'a str) -> Result<Option<f64>, ConfigError> {
        Ok(self.f64(k)?.map(Unit::DegPerM.to_core()))
    }
    /// A quantity per angle turned written per degree, returned per radian.
    pub(crate) fn per_deg(&mut self, k: &'a str) -> Result<Option<f64>, ConfigError> {
        Ok(self.f64(k)?.map(Unit::PerDeg.to_core()))
    }
    /// An angle per angle turned: a ratio, the same number in degrees as in radians.
    pub(crate) fn deg_per_deg(&mut self, k: &'a str) -> Result<Option<f64>, ConfigError> {
        Ok(self.f64(k)?.map(Unit::DegPerDeg.to_core()))
    }
    /// The core's radian name `old` of the key `new`: refused, naming `new` and its unit.
    pub(crate) fn renamed(&self, old: &str, new: &str, unit: Unit) -> Result<(), ConfigError> {
        if self.table.contains_key(old) {
            return Err(ConfigError::Renamed {
                path: self.path.to_string(),
                key: self.key(old),
                new_key: self.key(new),
                unit: unit.name().to_string(),
            });
        }
        Ok(())
    }
    /// An angle `rad` (read from the degrees key `k`) within `[lo, hi]` degrees, or an error
    /// naming the key and the range in degrees.
    pub fn check_deg_range(&self, rad: f64, lo: f64, hi: f64, k: &str) -> Result<(), ConfigError> {
        if rad >= lo.to_radians() && rad <= hi.to_radians() {
            Ok(())
        } else {
            Err(self.invalid(
                k,
                format!(
                    "must be in [{}, {}] degrees, got {}",
                    short_number(lo),
                    short_number(hi),
                    short_number(rad.to_degrees())
                ),
            ))
        }
    }
    /// A string that must be one of `choices` (given as `(text, value)`).
    pub fn choice<T: Copy>(
        &mut self,
        k: &'a str,
        choices: &[(&str, T)],
    ) -> Result<Option<T>, ConfigError> {
        let Some(v) = self.string(k)? else {
            return Ok(None);
        };
        match choices.iter().find(|(name, _)| *name == v) {
            Some((_, t)) => Ok(Some(*t)),
            None => {
                let names: Vec<String> = choices.iter().map(|(n, _)| format!("{n:?}")).collect();
                Err(self.invalid(k, format!("{v:?} is not one of {}", names.join(", "))))
            }
        }
    }
    pub fn u64(&mut self, k: &'a str) -> Result<Option<u64>, ConfigError> {
        match self.get(k) {
            None => Ok(None),
            Some(toml::Value::Integer(i)) if *i >= 0 => Ok(Some(*i as u64)),
            Some(v) => Err(self.wrong(k, "a non-negative integer", v)),
        }
    }
    pub fn u32(&mut self, k: &'a str) -> Result<Option<u32>, ConfigError> {
        match self.u64(k)? {
            None => Ok(None),
            Some(v) => u32::try_from(v)
                .map(Some)
                .map_err(|_| self.invalid(k, "too large".into())),
        }
    }
    /// A count (read as a `u32`: no config needs more).
    pub fn usize(&mut self, k: &'a str) -> Result<Option<usize>, ConfigError> {
        Ok(self.u32(k)?.map(|v| v as usize))
    }
    pub fn bool(&mut self, k: &'a str) -> Result<Option<bool>, ConfigError> {
        match self.get(k) {
            None => Ok(None),
            Some(toml::Value::Boolean(b)) => Ok(Some(*b)),
            Some(v) => Err(self.wrong(k, "true or false", v)),
        }
    }
    pub fn string(&mut self, k: &'a str) -> Result<Option<String>, ConfigError> {
        match self.get(k) {
            None => Ok(None),
            Some(toml::Value::String(s)) => Ok(Some(s.clone())),
            Some(v) => Err(self.wrong(k, "a string", v)),
        }
    }
    /// A subtable, to be read with a [`Section`] of its own.
    pub fn table(&mut self, k: &'a str) -> Result<Option<&'a toml::Table>, ConfigError> {
        match self.get(k) {
            None => Ok(None),
            Some(toml::Value::Table(t)) => Ok(Some(t)),
            Some(v) => Err(self.wrong(k, "a table", v)),
        }
    }
    /// Refuses the first key that was not read.
    pub fn finish(self) -> Result<(), ConfigError> {
        match self.table.keys().find(|k| !self.used.contains(k.as_str())) {
            None => Ok(()),
            Some(k) => Err(ConfigError::UnknownKey {
                path: self.path.to_string(),
                key: self.key(k),
                hint: self
                    .asked
                    .iter()
                    .find(|c| close(c, k))
                    .map(|c| format!(" (did you mean `{}`?)", self.key(c)))
                    .unwrap_or_default(),
            }),
        }
    }
}

/// A typo hint: same length ±1 and at most 2 differing positions after aligning the prefix.
fn close(a: &str, b: &str) -> bool {
    if a.len().abs_diff(b.len()) > 1 {
        return false;
    }
    let common = a.bytes().zip(b.bytes()).take_while(|(x, y)| x == y).count();
    let ra: Vec<u8> = a.bytes().rev().collect();
    let rb: Vec<u8> = b.bytes().rev().collect();
    let tail = ra.iter().zip(rb.iter()).take_while(|(x, y)| x == y).count();
    common + tail + 2 >= a.len().max(b.len())
}
