//! Writing result files into an output folder, remembering what was written.

use std::path::{Path, PathBuf};

use crate::error::AnalysisError;
use crate::error::io;

/// An output folder and the files written into it so far.
pub struct OutDir {
    pub dir: PathBuf,
    pub written: Vec<PathBuf>,
}

impl OutDir {
    pub fn create(dir: impl AsRef<Path>) -> Result<Self, AnalysisError> {
        let dir = dir.as_ref().to_path_buf();
        std::fs::create_dir_all(&dir).map_err(|e| io(&dir, e))?;
        Ok(OutDir {
            dir,
            written: Vec::new(),
        })
    }

    pub fn write(&mut self, name: &str, bytes: impl AsRef<[u8]>) -> Result<PathBuf, AnalysisError> {
        let p = self.dir.join(name);
        std::fs::write(&p, bytes).map_err(|e| io(&p, e))?;
        self.written.push(p.clone());
        Ok(p)
    }

    /// Writes `stem.svg` and its rasterisation `stem.png`.
    pub fn figure(&mut self, stem: &str, svg: &str) -> Result<(), AnalysisError> {
        self.write(&format!("{stem}.svg"), svg)?;
        let png = crate::plot::svg_to_png(svg, 2.0)?;
        self.write(&format!("{stem}.png"), png)?;
        Ok(())
    }

    pub fn json(&mut self, name: &str, v: &impl serde::Serialize) -> Result<(), AnalysisError> {
        let s = serde_json::to_string_pretty(v)
            .map_err(|e| AnalysisError::Invalid(format!("cannot write {name}: {e}")))?;
        self.write(name, s + "\n")?;
        Ok(())
    }
}

/// A number for a CSV cell: `NaN` for a missing value, else up to 6 significant decimals.
pub fn num(x: f64) -> String {
    if x.is_finite() {
        let s = format!("{x:.6}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" { "0".into() } else { s.to_string() }
    } else {
        "NaN".into()
    }
}

/// A CSV cell from text (quoted when needed).
pub fn cell(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// JSON has no NaN: serialise a non-finite f64 as null.
pub fn ser_nan_null<S: serde::Serializer>(x: &f64, s: S) -> Result<S::Ok, S::Error> {
    if x.is_finite() {
        s.serialize_f64(*x)
    } else {
        s.serialize_none()
    }
}
