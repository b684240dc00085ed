//! Pipeline validation: every error names the file, line and column and says what is wrong.

use panodecomp::pipeline::Pipeline;
mod common;
use std::path::Path;

fn errors(yaml: &str) -> String {
    match Pipeline::parse(
        yaml,
        "p.yaml",
        Path::new("/tmp"),
        &panodecomp::registry::standard(),
    ) {
        Ok(_) => panic!("expected an error for:\n{yaml}"),
        Err(e) => e.to_string(),
    }
}

const GOOD: &str = "name: t\nsource:\n  synth: { count: 2 }\nstages:\n  - id: a\n    kind: preview\n  - id: b\n    kind: preview\n    inputs: { image: input }\nsink:\n  dir: out\n";

#[test]
fn a_good_pipeline_validates_with_the_implicit_input_stage_first() {
    let p = Pipeline::parse(
        GOOD,
        "p.yaml",
        Path::new("/tmp"),
        &panodecomp::registry::standard(),
    )
    .expect("valid");
    let ids: Vec<_> = p.stages.iter().map(|s| s.id.as_str()).collect();
    assert_eq!(ids[0], "input");
    assert_eq!(p.stages[0].kind, "synth");
    assert_eq!(p.sink.dir, Path::new("/tmp/out"));
}

#[test]
fn unknown_key_has_its_position() {
    let e = errors(
        "name: t\nsource:\n  synth: { count: 2 }\nstages: []\nsink:\n  dir: out\n  colour: red\n",
    );
    assert!(e.starts_with("p.yaml:7:"), "{e}");
    assert!(e.contains("unknown field") && e.contains("colour"), "{e}");
}

#[test]
fn unknown_stage_kind_lists_the_known_ones() {
    let e = errors(&GOOD.replace("kind: preview\n  - id: b", "kind: segmentx\n  - id: b"));
    assert!(e.starts_with("p.yaml:6:11:"), "{e}");
    assert!(
        e.contains("unknown stage kind `segmentx`")
            && e.contains("known kinds: ")
            && e.contains("preview"),
        "{e}"
    );
}

#[test]
fn wrong_type_has_its_position() {
    let e = errors("name: t\nsource:\n  synth: { count: many }\nstages: []\nsink:\n  dir: out\n");
    assert!(e.starts_with("p.yaml:3:"), "{e}");
}

fn test_registry() -> panodecomp::registry::Registry {
    fn none(
        _: &panodecomp::registry::StageInput<'_>,
    ) -> Result<panodecomp::artifacts::Artifacts, panodecomp::registry::StageError> {
        Ok(panodecomp::artifacts::Artifacts::new())
    }
    common::registry(&[
        ("synth", true, none, &[], &["image"]),
        ("x", false, none, &["p"], &["q"]),
        ("y", false, none, &["q"], &["p"]),
    ])
}

#[test]
fn cycle_is_reported_on_its_stages() {
    let yaml = "name: t\nsource:\n  synth: { count: 2 }\nstages:\n  - id: a\n    kind: x\n  - id: b\n    kind: y\nsink:\n  dir: out\n";
    let e = match Pipeline::parse(yaml, "p.yaml", Path::new("/tmp"), &test_registry()) {
        Ok(_) => panic!("a cycle validated"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("p.yaml:5:9: stage `a` is part of a cycle"),
        "{e}"
    );
    assert!(
        e.contains("p.yaml:7:9: stage `b` is part of a cycle"),
        "{e}"
    );
}

const MAIN_LIKE: &str = "name: t\nsource:\n  synth: { count: 2 }\nstages:\n  - id: masks\n    kind: coarse_masks\n  - id: semantic\n    kind: semantic\n  - id: hdr\n    kind: hdr\nsink:\n  dir: out\n";

#[test]
fn ports_are_wired_by_name_and_type_not_by_order() {
    let p = Pipeline::parse(
        MAIN_LIKE,
        "p.yaml",
        Path::new("/tmp"),
        &panodecomp::registry::standard(),
    )
    .expect("valid");
    let masks = p.stages.iter().find(|s| s.id == "masks").expect("masks");
    let wired: Vec<(String, String, String)> = masks
        .bindings
        .iter()
        .map(|b| (b.port.clone(), b.stage.clone(), b.output.clone()))
        .collect();
    assert_eq!(
        wired,
        vec![
            ("image".into(), "input".into(), "image".into()),
            ("semantic".into(), "semantic".into(), "semantic".into()),
        ]
    );
    // The semantic stage's optional `hdr` port found its provider; the synthetic source's
    // ground truth (`gt.semantic`) is never a candidate for `semantic`.
    let sem = p
        .stages
        .iter()
        .find(|s| s.id == "semantic")
        .expect("semantic");
    assert!(sem
        .bindings
        .iter()
        .any(|b| b.port == "hdr" && b.stage == "hdr"));
    assert!(p
        .stages
        .iter()
        .flat_map(|s| &s.bindings)
        .all(|b| !b.output.starts_with("gt.")));
    // Parameters are stored in canonical form: every default filled in.
    assert_eq!(masks.params["top_k"], serde_json::json!(5));
}

#[test]
fn a_port_without_provider_is_named_with_its_line() {
    let e = errors("name: t\nsource:\n  synth: { count: 2 }\nstages:\n  - id: semantic\n    kind: semantic\n  - id: sun\n    kind: sun_direction\nsink:\n  dir: out\n");
    assert!(
        e.contains("p.yaml:8:11: input port `sunlight` (image) of stage `sun` has no provider"),
        "{e}"
    );
}

#[test]
fn an_ambiguous_port_must_be_wired_explicitly() {
    let two = "name: t\nsource:\n  synth: { count: 2 }\nstages:\n  - id: s1\n    kind: semantic\n  - id: s2\n    kind: semantic\n  - id: layout\n    kind: layout\nsink:\n  dir: out\n";
    let e = errors(two);
    assert!(
        e.contains(
            "p.yaml:10:11: input port `semantic` of stage `layout` is ambiguous: `s1`, `s2`"
        ),
        "{e}"
    );
    let fixed = two.replace(
        "kind: layout\n",
        "kind: layout\n    inputs: { semantic: s2 }\n",
    );
    let p = Pipeline::parse(
        &fixed,
        "p.yaml",
        Path::new("/tmp"),
        &panodecomp::registry::standard(),
    )
    .expect("explicit wiring resolves it");
    let layout = p.stages.iter().find(|s| s.id == "layout").expect("layout");
    assert_eq!(layout.bindings[0].stage, "s2");
    assert_eq!(layout.inputs, vec!["s2".to_string()]);
}

#[test]
fn a_type_mismatch_is_refused() {
    // coarse_sun is a mask; the sun search's `sunlight` port takes an image.
    let e = errors("name: t\nsource:\n  synth: { count: 2 }\nstages:\n  - id: semantic\n    kind: semantic\n  - id: masks\n    kind: coarse_masks\n  - id: sun\n    kind: sun_direction\n    inputs: { sunlight: masks.coarse_sun }\nsink:\n  dir: out\n");
    assert!(
        e.contains("type mismatch: input port `sunlight` of stage `sun` takes image, but `masks.coarse_sun` is mask"),
        "{e}"
    );
    assert!(e.starts_with("p.yaml:11:"), "{e}");
}

struct Cheat;

impl panodecomp::registry::Kind for Cheat {
    type Params = common::NoParams;
    fn name(&self) -> &'static str {
        "cheat"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "reads the answer"
    }
    fn inputs(&self) -> Vec<panodecomp::registry::Port> {
        vec![panodecomp::registry::Port::new(
            "gt.semantic",
            panodecomp::registry::ArtifactType::Labels,
        )]
    }
    fn outputs(&self) -> Vec<panodecomp::registry::Port> {
        Vec::new()
    }
    fn instantiate(
        &self,
        _: &common::NoParams,
    ) -> Result<Box<dyn panodecomp::registry::Stage>, panodecomp::registry::StageError> {
        Err(panodecomp::registry::StageError::Failed("never".into()))
    }
}

#[test]
fn ground_truth_never_feeds_an_inference_stage() {
    let e = errors("name: t\nsource:\n  synth: { count: 2 }\nstages:\n  - id: semantic\n    kind: semantic\n  - id: sun\n    kind: sun_direction\n    inputs: { sunlight: input.gt.sunlight }\nsink:\n  dir: out\n");
    assert!(
        e.contains(
            "stage `sun` (kind `sun_direction`) would read ground truth `input.gt.sunlight`"
        ),
        "{e}"
    );
    assert!(e.starts_with("p.yaml:9:"), "{e}");
    // A kind that declares a ground-truth input without being an evaluation kind cannot
    // even be registered.
    let mut r = panodecomp::registry::standard();
    let e = r.register(Cheat).expect_err("refused").to_string();
    assert!(e.contains("only evaluation kinds"), "{e}");
}

#[test]
fn an_unknown_port_or_provider_is_named() {
    let e = errors(&GOOD.replace("inputs: { image: input }", "inputs: { picture: input }"));
    assert!(
        e.contains("stage `b` (kind `preview`) has no input port `picture`"),
        "{e}"
    );
    let e = errors(&GOOD.replace("inputs: { image: input }", "inputs: { image: nothere }"));
    assert!(
        e.contains("stage `b` wires port `image` to `nothere`, which is not a stage"),
        "{e}"
    );
    assert!(e.starts_with("p.yaml:9:"), "{e}");
}

#[test]
fn bad_parameter_for_the_kind_is_explained() {
    let e = errors(&GOOD.replace(
        "kind: preview\n  - id: b",
        "kind: preview\n    params: { width: 3 }\n  - id: b",
    ));
    assert!(
        e.contains("p.yaml:7:")
            && e.contains("bad params for stage `a` (kind `preview`): width must be even"),
        "{e}"
    );
    let e = errors(&GOOD.replace(
        "kind: preview\n  - id: b",
        "kind: preview\n    params: { widht: 64 }\n  - id: b",
    ));
    assert!(e.contains("unknown field `widht`"), "{e}");
}

#[test]
fn invalid_yaml_syntax_is_an_error_not_a_crash() {
    let e = errors("name: [unclosed\nsource: {\n");
    assert!(e.starts_with("p.yaml:"), "{e}");
}

/// `panodecomp validate` on `yaml` written to `dir/name`: exit code and stderr.
fn validate_file(dir: &Path, name: &str, yaml: &str) -> (Option<i32>, String) {
    let f = dir.join(name);
    std::fs::write(&f, yaml).expect("write pipeline");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_panodecomp"))
        .arg("validate")
        .arg(&f)
        .output()
        .expect("run");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

#[test]
fn validate_command_exits_2_on_errors() {
    let d = common::tmpdir("validate");
    let (code, err) = validate_file(
        &d,
        "bad.yaml",
        "name: t\nsource:\n  synth: { count: 2 }\nstages:\n  - id: a\n    kind: nope\nsink:\n  dir: out\n",
    );
    assert_eq!(code, Some(2));
    assert!(
        err.contains("bad.yaml:6:11: unknown stage kind `nope`"),
        "{err}"
    );
    let ok = std::process::Command::new(env!("CARGO_BIN_EXE_panodecomp"))
        .args(["validate", "pipelines/decompose.yaml"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run");
    assert_eq!(
        ok.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    // The sun search with no provider of sunlight: exit 2, naming the port and the line.
    let (code, err) = validate_file(
        &d,
        "nosun.yaml",
        "name: t\nsource:\n  synth: { count: 2 }\nstages:\n  - id: semantic\n    kind: semantic\n  - id: sun\n    kind: sun_direction\nsink:\n  dir: out\n",
    );
    assert_eq!(code, Some(2));
    assert!(
        err.contains(
            "nosun.yaml:8:11: input port `sunlight` (image) of stage `sun` has no provider"
        ),
        "{err}"
    );
}

#[test]
fn the_readme_example_pipeline_is_valid() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"))
        .expect("README.md");
    let start = readme.find("```yaml\n").expect("a yaml block in README.md") + 8;
    let end = start + readme[start..].find("```").expect("closed block");
    if let Err(e) = Pipeline::parse(
        &readme[start..end],
        "README.md",
        Path::new("/tmp"),
        &panodecomp::registry::standard(),
    ) {
        panic!("README's example pipeline is invalid:\n{e}");
    }
}
