//! CSV rows written by serde: a row is a `#[derive(Serialize)]` struct,
//! its header the struct's field names, and `csv::Writer` does the quoting.
//! Floats keep Rust's shortest round-trip `Display` form (`0`, `12.5`,
//! `NaN`) through [`display`], the form the files had before they were
//! written by serde, so existing files and readers stay valid.

use serde::{Serialize, Serializer};

/// `value` as one CSV line, without the line end.
pub fn line<T: Serialize>(value: &T) -> String {
    write(value, false)
}

/// The header line of `T` (its field names), from any value of it.
pub fn header<T: Serialize>(value: &T) -> String {
    let both = write(value, true);
    both.lines().next().unwrap_or_default().to_owned()
}

fn write<T: Serialize>(value: &T, headers: bool) -> String {
    let mut w = csv::WriterBuilder::new()
        .has_headers(headers)
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    w.serialize(value)
        .expect("rows of numbers always serialise");
    let bytes = w.into_inner().expect("writing to memory cannot fail");
    let text = String::from_utf8(bytes).expect("csv writes the UTF-8 it is given");
    text.trim_end_matches('\n').to_owned()
}

/// A number in its `Display` form (`serialize_with`).
pub fn display<T: std::fmt::Display, S: Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(v)
}

/// A number with three decimals (`serialize_with`; seconds of wall time).
pub fn fixed3<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(&format_args!("{v:.3}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Row {
        name: &'static str,
        #[serde(serialize_with = "display")]
        x: f32,
        #[serde(serialize_with = "display")]
        y: f64,
        #[serde(serialize_with = "fixed3")]
        t: f64,
    }

    #[test]
    fn rows_by_hand() {
        let r = Row {
            name: "a,b",
            x: 0.0,
            y: f64::NAN,
            t: 2.0 / 3.0,
        };
        assert_eq!(header(&r), "name,x,y,t");
        assert_eq!(line(&r), "\"a,b\",0,NaN,0.667");
        let r = Row {
            name: "c",
            x: 1e-7,
            y: 12.5,
            t: 0.0,
        };
        assert_eq!(line(&r), "c,0.0000001,12.5,0.000");
    }
}
