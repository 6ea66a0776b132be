//! Conversion settings: what a `--config` file (TOML or JSON, `schemas/config.schema.json`)
//! holds, what command-line flags override, and what `rigmo config --print` shows.

use crate::writers::gltf::WeightEncoding;
use crate::{ConvertError, ConvertOptions};
use rigmo::SolverConfig;
use std::path::Path;

/// Output formats a batch writes per asset (single conversions name files with `-o`).
pub const FORMATS: &[&str] = &["glb", "gltf", "usda", "usdc", "usdz", "pc2"];

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Settings {
    pub solver: SolverConfig,
    /// Skin weight encoding (glTF normalised integers; USD gets the same values).
    pub weights: WeightEncoding,
    /// Frames the Chamfer distances average over (0 = all).
    pub chamfer_frames: usize,
    /// Frame rate for inputs that store none (PC2, OBJ folders); `None` = the file's own, else 30.
    pub fps: Option<f64>,
    /// Batch mode: the formats written for every asset.
    pub formats: Vec<String>,
    /// Batch mode: assets converted at once (`None` = one per core).
    pub jobs: Option<usize>,
    /// Write KHR_mesh_quantization positions/normals and quantised rotations in glTF.
    pub quantize: bool,
    /// Solver initialisation: "auto" (clustering restarts and the RigMo network's
    /// partition compete in a pilot; the best goes on), "cluster" (motion-aware clustering
    /// only), "network" (the network's bones as a partition that clustering refines) or
    /// "network-weights" (its Gaussian weights as the solver's start).
    pub init: String,
    /// Trained network weights (`rigmo train --out`), with their `.json` config beside
    /// them; `None` = the weights compiled into rigmo (`models/rigmo-cpu.safetensors`).
    pub model: Option<std::path::PathBuf>,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            solver: SolverConfig::default(),
            weights: WeightEncoding::U16,
            chamfer_frames: ConvertOptions::default().chamfer_frames,
            fps: None,
            formats: vec!["glb".into()],
            jobs: None,
            quantize: false,
            init: "auto".into(),
            model: None,
        }
    }
}

impl Settings {
    /// Reads a config file: `.toml`, else JSON.
    pub fn load(path: &Path) -> Result<Settings, ConvertError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConvertError::io(path, e))?;
        // Some Windows editors save UTF-8 with a byte-order mark; it is not part of the text.
        let text = text.strip_prefix('\u{feff}').unwrap_or(&text);
        let is_toml = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("toml"));
        let settings: Settings = if is_toml {
            toml::from_str(text).map_err(|e| ConvertError::Parse {
                path: path.to_path_buf(),
                line: e.span().map(|s| line_of(text, s.start)).unwrap_or(0),
                message: e.message().to_string(),
            })?
        } else {
            serde_json::from_str(text).map_err(|e| ConvertError::Parse {
                path: path.to_path_buf(),
                line: e.line(),
                message: e.to_string(),
            })?
        };
        settings.check(path)?;
        Ok(settings)
    }

    /// Rejects values no conversion could use, naming the setting.
    pub fn check(&self, path: &Path) -> Result<(), ConvertError> {
        let bad = |name: &'static str, reason: String| ConvertError::Rig {
            path: path.to_path_buf(),
            source: rigmo::RigError::InvalidOption { name, reason },
        };
        for f in &self.formats {
            if !FORMATS.contains(&f.as_str()) {
                return Err(bad("formats", format!("unknown format '{f}'; use {}", FORMATS.join(", "))));
            }
        }
        if self.formats.is_empty() {
            return Err(bad("formats", "name at least one output format".into()));
        }
        if let Some(f) = self.fps {
            if !(f.is_finite() && f > 0.0) {
                return Err(bad("fps", format!("must be a positive number, not {f}")));
            }
        }
        match self.init.as_str() {
            "auto" | "cluster" | "network" | "network-weights" => {}
            other => return Err(bad("init", format!("'{other}': use auto, cluster, network or network-weights"))),
        }
        if self.jobs == Some(0) {
            return Err(bad("jobs", "must be at least 1".into()));
        }
        Ok(())
    }

    /// How the network starts the solver, for the network initialisations.
    pub fn network_start(&self) -> Option<crate::driver::NetworkStart> {
        match self.init.as_str() {
            "auto" => Some(crate::driver::NetworkStart::Proposal),
            "network" => Some(crate::driver::NetworkStart::Partition),
            "network-weights" => Some(crate::driver::NetworkStart::Weights),
            _ => None,
        }
    }

    pub fn convert_options(&self) -> ConvertOptions {
        ConvertOptions {
            solver: self.solver.clone(),
            chamfer_frames: self.chamfer_frames,
            weights: self.weights,
        }
    }

    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("settings serialise to TOML")
    }
}

/// The 1-based line holding byte `offset` of `text`. Counting the newlines before it, not
/// `lines()`, keeps a span that starts a line (an unknown key at column 0) on its own line.
fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())].iter().filter(|&&b| b == b'\n').count() + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_and_json_configs_read_the_same() {
        let dir = std::env::temp_dir().join(format!("rigmo-settings-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let toml_path = dir.join("a.toml");
        std::fs::write(
            &toml_path,
            "formats = [\"glb\", \"usda\"]\nweights = \"u8\"\n[solver]\nbones = 12\n",
        )
        .unwrap();
        let json_path = dir.join("a.json");
        std::fs::write(
            &json_path,
            r#"{"formats": ["glb", "usda"], "weights": "u8", "solver": {"bones": 12}}"#,
        )
        .unwrap();
        let a = Settings::load(&toml_path).unwrap();
        let b = Settings::load(&json_path).unwrap();
        assert_eq!(a, b);
        // The same files saved with a UTF-8 byte-order mark.
        for (path, marked) in [(&toml_path, dir.join("m.toml")), (&json_path, dir.join("m.json"))] {
            std::fs::write(&marked, ["\u{feff}", &std::fs::read_to_string(path).unwrap()].concat()).unwrap();
            assert_eq!(Settings::load(&marked).unwrap(), a, "{}", marked.display());
        }
        assert_eq!(a.solver.bones, 12);
        assert_eq!(a.solver.iterations, SolverConfig::default().iterations);
        assert_eq!(a.weights, WeightEncoding::U8);
        // The printed form reads back to the same settings.
        assert_eq!(toml::from_str::<Settings>(&a.to_toml()).unwrap(), a);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unknown_keys_and_bad_values_are_refused_with_their_name() {
        let dir = std::env::temp_dir().join(format!("rigmo-settings-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("b.toml");
        std::fs::write(&p, "bonez = 3\n").unwrap();
        let e = Settings::load(&p).unwrap_err().to_string();
        assert!(e.contains("bonez"), "{e}");
        // The line named is the offending key's own, at column 0 or indented, at the top
        // level or in a table, and for an inline table the line that holds it.
        for (text, line) in [
            ("# preset\nweights = \"u16\"\nfoo = 1\n", 3),
            ("weights = \"u16\"\n\n[solver]\nbones = 16\nbonez = 3\nseed = 1\n", 5),
            ("[solver]\nbones = 16\n  bonez = 3\n", 3),
            ("weights = \"u16\"\nsolver = { bones = 16, bonez = 2 }\n", 2),
        ] {
            std::fs::write(&p, text).unwrap();
            match Settings::load(&p).unwrap_err() {
                ConvertError::Parse { line: got, message, .. } => assert_eq!(got, line, "{text:?}: {message}"),
                other => panic!("{text:?}: {other}"),
            }
        }
        std::fs::write(&p, "formats = [\"fbx\"]\n").unwrap();
        let e = Settings::load(&p).unwrap_err().to_string();
        assert!(e.contains("fbx"), "{e}");
        for (text, named) in [
            ("[solver]\niterations = \"many\"\n", "many"),
            ("[solver]\ntolerance = -0.1\n", "-0.1"),
            ("[solver]\ntolerance = \"small\"\n", "small"),
            ("[solver]\nrest_iterations = \"all\"\n", "all"),
        ] {
            std::fs::write(&p, text).unwrap();
            let e = Settings::load(&p).unwrap_err().to_string();
            assert!(e.contains(named), "{text}: {e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Writes `text` as `dir/name`, loads it, and checks that it prints and reads back.
    fn load_checked(dir: &Path, name: &str, text: &str) -> Settings {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let s = Settings::load(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(toml::from_str::<Settings>(&s.to_toml()).unwrap(), s, "{name} prints and reads back");
        s
    }

    #[test]
    fn iterations_rest_iterations_and_tolerance_read_as_a_number_or_auto_in_toml_and_json() {
        use rigmo::{Iterations, Tolerance};
        let dir = std::env::temp_dir().join(format!("rigmo-settings-auto-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // Both iteration bounds are an `Iterations`: one table reads either field.
        let bound = |s: &Settings| s.solver.iterations;
        let rest_bound = |s: &Settings| s.solver.rest_iterations;
        for (name, text, field, expected) in [
            (
                "a.toml",
                "[solver]\niterations = 250\n",
                bound as fn(&Settings) -> Iterations,
                Iterations::Fixed(250),
            ),
            ("b.toml", "[solver]\niterations = \"auto\"\n", bound, Iterations::Auto),
            ("c.json", r#"{"solver": {"iterations": 0}}"#, bound, Iterations::Fixed(0)),
            ("d.json", r#"{"solver": {"iterations": "auto"}}"#, bound, Iterations::Auto),
            ("i.toml", "[solver]\nrest_iterations = 0\n", rest_bound, Iterations::Fixed(0)),
            ("j.json", r#"{"solver": {"rest_iterations": "auto"}}"#, rest_bound, Iterations::Auto),
        ] {
            assert_eq!(field(&load_checked(&dir, name, text)), expected, "{name}");
        }
        for (name, text, expected) in [
            ("e.toml", "[solver]\ntolerance = 0.0005\n", Tolerance::Fixed(0.0005)),
            ("f.toml", "[solver]\ntolerance = \"auto\"\n", Tolerance::Auto),
            ("g.json", r#"{"solver": {"tolerance": 0}}"#, Tolerance::Fixed(0.0)),
            ("h.json", r#"{"solver": {"tolerance": "AUTO"}}"#, Tolerance::Auto),
        ] {
            assert_eq!(load_checked(&dir, name, text).solver.tolerance, expected, "{name}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
