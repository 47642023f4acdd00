//! Parser throughput, in bytes of G-code per second, against the `gcode` crate (0.7) on the
//! same inputs: a generated program of short G1/G2/G3 blocks (the shape of CAM contour
//! output) and the whole shared corpus concatenated.
//!
//! `feedopt::syntax::parse` builds the full lossless tree (items, spans, expression arena,
//! diagnostics), so the like-for-like comparison is `gcode::parse`, which builds its AST; the
//! `gcode::core` visitor that only counts is the floor of what parsing costs in that crate.
//! `gcode` takes `&str`, so the corpus (which holds non-UTF-8 bytes) is converted once, lossily,
//! outside the timed loop; both crates are timed on the same text.
//!
//! The `interpret/*` groups time parse + interpret (bytes to motion segments) on the same
//! inputs; the generated program is valid throughout (arcs are half circles about the chord's
//! midpoint) so the interpreter runs it to the end.
//!
//! Run with `cargo bench --bench parse -- --warm-up-time 1 --measurement-time 3`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use gcode::core::{
    BlockVisitor, CommandVisitor, ControlFlow, Diagnostics, HasDiagnostics, Noop, Number,
    ProgramVisitor, Span, Value,
};
use std::hint::black_box;

/// Size of the generated program, in bytes (at least 5 MB).
const GENERATED_BYTES: usize = 6 << 20;

/// A deterministic program of short motion blocks: a pseudo-random walk of G1 moves with a
/// feed, and G2/G3 arcs with I/J centre offsets, all in millimetres with three decimals.
fn generated_program(bytes: usize) -> String {
    // A 64-bit LCG (Knuth's MMIX constants): the same program on every machine.
    let mut state: u64 = 0x2545_f491_4f6c_dd1d;
    let mut next = move |range: i64| {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((state >> 33) as i64).rem_euclid(range)
    };
    let mm = |thousandths: i64| {
        format!(
            "{}{}.{:03}",
            if thousandths < 0 { "-" } else { "" },
            thousandths.abs() / 1000,
            thousandths.abs() % 1000
        )
    };
    let mut out = String::with_capacity(bytes + 64);
    out.push_str("G21 G90 G17\nG0 X0 Y0 Z5.\nG1 Z-1. F300\n");
    let (mut x, mut y) = (0i64, 0i64);
    while out.len() < bytes {
        let (x0, y0) = (x, y);
        x = (x + next(20_001) - 10_000).clamp(-150_000, 150_000);
        y = (y + next(20_001) - 10_000).clamp(-150_000, 150_000);
        // Arcs are half circles about the chord's midpoint (to the thousandth), so that the
        // program is valid and the interpreter benchmark runs it to the end.
        let (i, j) = ((x - x0) / 2, (y - y0) / 2);
        // A chord too short for an arc (the walk clamped at the border) is a line.
        let short = (x - x0).abs() + (y - y0).abs() < 10;
        match next(10) {
            _ if short => out.push_str(&format!("G1 X{} Y{}\n", mm(x), mm(y))),
            0..=5 => out.push_str(&format!(
                "G1 X{} Y{} F{}\n",
                mm(x),
                mm(y),
                600 + 100 * next(20)
            )),
            6 | 7 => out.push_str(&format!("G2 X{} Y{} I{} J{}\n", mm(x), mm(y), mm(i), mm(j))),
            _ => out.push_str(&format!("G3 X{} Y{} I{} J{}\n", mm(x), mm(y), mm(i), mm(j))),
        }
    }
    out.push_str("G0 Z5.\nM2\n");
    out
}

/// The test suite's corpus helpers (one definition of "a corpus file").
#[path = "../tests/all/common.rs"]
#[allow(dead_code)] // the tests use more of it
mod common;

/// Every corpus file (all but SOURCES.md), in sorted order; none without the corpus (then
/// only the generated program is measured).
fn corpus_files() -> Vec<Vec<u8>> {
    let Some(c) = common::corpus("the corpus benchmarks") else {
        return Vec::new();
    };
    c.files().iter().map(|rel| c.read(rel)).collect()
}

/// The corpus files joined by newlines.
fn corpus(files: &[Vec<u8>]) -> Vec<u8> {
    let mut all = Vec::new();
    for f in files {
        all.extend_from_slice(f);
        all.push(b'\n');
    }
    all
}

/// A `gcode::core` visitor that counts blocks, commands and arguments and sums the argument
/// values, so that every value is produced.
#[derive(Default)]
struct Counter {
    blocks: usize,
    codes: usize,
    args: usize,
    sum: f32,
    diag: Noop,
}

impl HasDiagnostics for Counter {
    fn diagnostics(&mut self) -> &mut dyn Diagnostics {
        &mut self.diag
    }
}

struct Block<'a>(&'a mut Counter);
struct Command<'a>(&'a mut Counter);

impl HasDiagnostics for Block<'_> {
    fn diagnostics(&mut self) -> &mut dyn Diagnostics {
        &mut self.0.diag
    }
}

impl HasDiagnostics for Command<'_> {
    fn diagnostics(&mut self) -> &mut dyn Diagnostics {
        &mut self.0.diag
    }
}

impl ProgramVisitor for Counter {
    #[allow(refining_impl_trait)]
    fn start_block(&mut self) -> ControlFlow<Block<'_>> {
        self.blocks += 1;
        ControlFlow::Continue(Block(self))
    }
}

impl Block<'_> {
    fn command(&mut self) -> ControlFlow<Command<'_>> {
        self.0.codes += 1;
        ControlFlow::Continue(Command(&mut *self.0))
    }
}

impl BlockVisitor for Block<'_> {
    #[allow(refining_impl_trait)]
    fn start_general_code(&mut self, _: Number) -> ControlFlow<Command<'_>> {
        self.command()
    }
    #[allow(refining_impl_trait)]
    fn start_miscellaneous_code(&mut self, _: Number) -> ControlFlow<Command<'_>> {
        self.command()
    }
    #[allow(refining_impl_trait)]
    fn start_tool_change_code(&mut self, _: Number) -> ControlFlow<Command<'_>> {
        self.command()
    }
    fn word_address(&mut self, _: char, value: Value<'_>, _: Span) {
        count(self.0, value);
    }
}

impl CommandVisitor for Command<'_> {
    fn argument(&mut self, _: char, value: Value<'_>, _: Span) {
        count(self.0, value);
    }
}

fn count(c: &mut Counter, value: Value<'_>) {
    c.args += 1;
    if let Value::Literal(v) = value {
        c.sum += v;
    }
}

fn feedopt_parse(src: &[u8]) -> usize {
    let p = feedopt::syntax::parse(black_box(src));
    p.items().len() + p.diagnostics().len()
}

fn feedopt_interpret(src: &[u8]) -> usize {
    let p = feedopt::syntax::parse(black_box(src));
    let out = feedopt::interp::interpret(&p, &feedopt::interp::Settings::default());
    out.segments.len() + out.diagnostics.len()
}

fn gcode_ast(src: &str) -> usize {
    match gcode::parse(black_box(src)) {
        Ok(p) => p
            .blocks
            .iter()
            .map(|b| 1 + b.codes.len() + b.word_addresses.len())
            .sum(),
        Err(d) => d.iter().count(),
    }
}

fn gcode_core(src: &str) -> usize {
    let mut c = Counter::default();
    gcode::core::parse(black_box(src), &mut c);
    black_box(c.sum);
    c.blocks + c.codes + c.args
}

fn bench(c: &mut Criterion) {
    let generated = generated_program(GENERATED_BYTES);
    let files = corpus_files();
    let corpus_bytes = corpus(&files);
    // The generated program must interpret to the end, or the interpreter benchmark measures
    // nothing.
    let check = feedopt::interp::interpret(
        &feedopt::syntax::parse(generated.as_bytes()),
        &feedopt::interp::Settings::default(),
    );
    assert!(!check.has_errors(), "{:?}", check.diagnostics.first());
    assert!(check.segments.len() > 100_000);
    let corpus_text = String::from_utf8_lossy(&corpus_bytes).into_owned();
    // Both crates parse the same text: the lossy conversion only touches the few bytes that
    // were not UTF-8.
    let mut inputs = vec![("generated", generated)];
    if !files.is_empty() {
        inputs.push(("corpus", corpus_text));
    }
    for (name, text) in &inputs {
        let mut group = c.benchmark_group(format!("parse/{name}"));
        group.throughput(Throughput::Bytes(text.len() as u64));
        group.sample_size(20);
        group.bench_with_input(BenchmarkId::from_parameter("feedopt"), text, |b, t| {
            b.iter(|| black_box(feedopt_parse(t.as_bytes())))
        });
        group.bench_with_input(BenchmarkId::from_parameter("gcode-ast"), text, |b, t| {
            b.iter(|| black_box(gcode_ast(t)))
        });
        group.bench_with_input(
            BenchmarkId::from_parameter("gcode-core-visitor"),
            text,
            |b, t| b.iter(|| black_box(gcode_core(t))),
        );
        group.finish();
        // Parse and interpret: the whole front end, bytes to motion segments. Corpus files are
        // interpreted one by one (the interpreter stops at a file's first error, as LinuxCNC).
        let mut group = c.benchmark_group(format!("interpret/{name}"));
        group.throughput(Throughput::Bytes(text.len() as u64));
        group.sample_size(10);
        if *name == "corpus" {
            group.bench_function(BenchmarkId::from_parameter("feedopt"), |b| {
                b.iter(|| files.iter().map(|f| feedopt_interpret(f)).sum::<usize>())
            });
        } else {
            group.bench_with_input(BenchmarkId::from_parameter("feedopt"), text, |b, t| {
                b.iter(|| black_box(feedopt_interpret(t.as_bytes())))
            });
        }
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
