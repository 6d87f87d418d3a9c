//! Validates every shader with naga at build time (no GPU needed), so a shader error fails `cargo build`
//! with its file and line. Stage shaders (shaders/*.wgsl) may pull shared code with
//! `//!include shared/NAME.wgsl` lines; the assembled sources go to OUT_DIR and are embedded from there.
//! Also emits the byte layout naga computes for every WGSL struct, so tests can check that each
//! `#[repr(C)]` mirror on the Rust side matches it.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// One stretch of assembled source: lines [start, start + len) came from `file` starting at `first`.
struct Piece {
    start: u32,
    len: u32,
    file: PathBuf,
    first: u32,
}

fn assemble(root: &Path, rel: &Path, out: &mut String, map: &mut Vec<Piece>, seen: &mut Vec<PathBuf>) {
    if seen.iter().any(|s| s == rel) {
        return; // each file once, however many stages or shared files include it
    }
    seen.push(rel.to_path_buf());
    let text = std::fs::read_to_string(root.join(rel)).unwrap_or_else(|e| panic!("{}: {e}", rel.display()));
    let mut run_start: Option<(u32, u32)> = None; // (assembled line, file line) of the current run
    let mut line_no = out.lines().count() as u32 + 1;
    for (i, line) in text.lines().enumerate() {
        let file_line = i as u32 + 1;
        if let Some(inc) = line.trim().strip_prefix("//!include ") {
            if let Some((s, f)) = run_start.take() {
                map.push(Piece { start: s, len: line_no - s, file: rel.to_path_buf(), first: f });
            }
            assemble(root, &Path::new("shaders").join(inc.trim()), out, map, seen);
            line_no = out.lines().count() as u32 + 1;
            continue;
        }
        run_start.get_or_insert((line_no, file_line));
        out.push_str(line);
        out.push('\n');
        line_no += 1;
    }
    if let Some((s, f)) = run_start {
        map.push(Piece { start: s, len: line_no - s, file: rel.to_path_buf(), first: f });
    }
}

fn locate(map: &[Piece], line: u32) -> (String, u32) {
    map.iter()
        .find(|p| line >= p.start && line < p.start + p.len)
        .map(|p| (p.file.display().to_string(), p.first + line - p.start))
        .unwrap_or_else(|| ("<assembled>".into(), line))
}

fn fail(map: &[Piece], loc: Option<naga::SourceLocation>, msg: &str, detail: &str) -> ! {
    let (file, line, col) = match loc {
        Some(l) => {
            let (f, line) = locate(map, l.line_number);
            (f, line, l.line_position)
        }
        None => (map.first().map(|p| p.file.display().to_string()).unwrap_or_default(), 0, 0),
    };
    // The first line is what cargo shows; the detail carries naga's own report.
    panic!("\n{file}:{line}:{col}: shader error: {msg}\n{detail}");
}

fn validate(map: &[Piece], src: &str) -> naga::Module {
    // naga's own report counts lines of the assembled source; say so, the first line maps them back.
    let label = format!("{} with its includes", map.last().map(|p| p.file.display().to_string()).unwrap_or_default());
    let module = naga::front::wgsl::parse_str(src)
        .unwrap_or_else(|e| fail(map, e.location(src), e.message(), &e.emit_to_string_with_path(src, &label)));
    let mut v = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::default());
    if let Err(e) = v.validate(&module) {
        let mut msg = e.as_inner().to_string();
        let mut source = std::error::Error::source(e.as_inner());
        while let Some(s) = source {
            write!(msg, ": {s}").unwrap();
            source = s.source();
        }
        fail(map, e.location(src), &msg, &e.emit_to_string_with_path(src, &label));
    }
    module
}

fn main() {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap());
    let out_dir = PathBuf::from(std::env::var("OUT_DIR").unwrap());
    std::fs::create_dir_all(out_dir.join("shaders")).unwrap();
    println!("cargo:rerun-if-changed=shaders");
    // Two checkouts built in turn into one target folder share this script's output, and cargo
    // judges it fresh by the files' times alone: scripts/setup.sh names the checkout, so that
    // switching reruns the script (and rebuilds the crate) instead of keeping the other's shaders.
    println!("cargo:rerun-if-env-changed=GRASP_GPU_CHECKOUT");

    let list = |dir: &Path| {
        let mut v: Vec<PathBuf> = std::fs::read_dir(root.join(dir))
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "wgsl"))
            .map(|p| dir.join(p.file_name().unwrap()))
            .collect();
        v.sort();
        v
    };

    let mut layouts = String::from(
        "/// (WGSL struct, size, [(member, offset)]) as naga lays them out.\npub const WGSL_LAYOUTS: &[(&str, u32, &[(&str, u32)])] = &[\n",
    );
    let mut registry =
        String::from("/// (stage name, assembled WGSL source) of every stage shader.\npub const SHADERS: &[(&str, &str)] = &[\n");
    let mut seen_structs: Vec<String> = Vec::new();

    // Shared files alone first, so an error there is reported once and the layouts come from them.
    for rel in list(Path::new("shaders/shared")) {
        println!("cargo:rerun-if-changed={}", rel.display());
        let (mut src, mut map) = (String::new(), Vec::new());
        assemble(&root, &rel, &mut src, &mut map, &mut Vec::new());
        let module = validate(&map, &src);
        for (_, ty) in module.types.iter() {
            if let (Some(name), naga::TypeInner::Struct { members, span }) = (&ty.name, &ty.inner) {
                if seen_structs.contains(name) {
                    continue;
                }
                seen_structs.push(name.clone());
                write!(layouts, "    (\"{name}\", {span}, &[").unwrap();
                for m in members {
                    write!(layouts, "(\"{}\", {}), ", m.name.as_deref().unwrap_or(""), m.offset).unwrap();
                }
                layouts.push_str("]),\n");
            }
        }
    }
    for rel in list(Path::new("shaders")) {
        println!("cargo:rerun-if-changed={}", rel.display());
        let (mut src, mut map) = (String::new(), Vec::new());
        assemble(&root, &rel, &mut src, &mut map, &mut Vec::new());
        validate(&map, &src);
        let name = rel.file_stem().unwrap().to_str().unwrap().to_string();
        std::fs::write(out_dir.join("shaders").join(format!("{name}.wgsl")), &src).unwrap();
        writeln!(registry, "    (\"{name}\", include_str!(concat!(env!(\"OUT_DIR\"), \"/shaders/{name}.wgsl\"))),").unwrap();
    }
    layouts.push_str("];\n");
    registry.push_str("];\n");
    std::fs::write(out_dir.join("wgsl_layouts.rs"), layouts).unwrap();
    std::fs::write(out_dir.join("shaders.rs"), registry).unwrap();
}
