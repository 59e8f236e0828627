//! The documentation's examples are real: what a page shows a user to type works.

use ejecta::config::Config;
use ejecta::physics::materials::MaterialLibrary;
use std::path::Path;

/// The first fenced block of `lang` after `heading` in a Markdown file.
fn block_after(path: &str, heading: &str, lang: &str) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let after = &text[text.find(heading).unwrap_or_else(|| panic!("{path}: no {heading}"))..];
    let start = after.find(&format!("```{lang}\n")).expect("a fenced block") + lang.len() + 4;
    after[start..start + after[start..].find("```").unwrap()].to_string()
}

/// docs/config.md's annotated example is the main job's config, key for key.
#[test]
fn the_annotated_config_example_is_the_main_job() {
    let lib = MaterialLibrary::builtin();
    let example = block_after("docs/config.md", "## An annotated example", "toml");
    let (doc, _) = Config::parse(&example, Path::new("docs/config.md"), &lib).unwrap();
    let (file, _) = Config::load(Path::new("configs/oblique45-v3.56-n1e4.toml"), &lib).unwrap();
    assert_eq!(doc, file, "differences: {:?}", doc.differences(&file));
}
