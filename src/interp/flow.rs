//! O-word control flow: a scan before execution that pairs every O-word statement with the
//! statements it jumps to, so execution is a program counter over lines plus a call stack.
//!
//! Pairing follows LinuxCNC: statements pair by label and nesting (`o100 if` … `o100 endif`),
//! `oN do` … `oN while [c]` is a do-while, numbered labels may be reused in different
//! subroutines, and a `sub` … `endsub` body is skipped when reached in the main flow.

use crate::diag::{Diagnostic, Span};
use crate::syntax::{ItemKind, OKeyword, OLabel, Program};
use std::collections::HashMap;

/// Where each O-word statement jumps. Indices are line indices into [`Program::lines`].
#[derive(Debug, Default)]
pub struct Flow {
    /// The O-word statement of a line, if it has one: (index into `Program::owords`, item span).
    pub stmt: HashMap<usize, (u32, Span)>,
    /// `sub` line → its `endsub` line.
    pub sub_end: HashMap<usize, usize>,
    /// Subroutine label → its `sub` line.
    pub subs: HashMap<OLabel, usize>,
    /// `if`/`elseif` line → the next `elseif`/`else`/`endif` of the same chain.
    pub next_branch: HashMap<usize, usize>,
    /// `if`/`elseif`/`else` line → the chain's `endif` line.
    pub endif: HashMap<usize, usize>,
    /// Loop head (`while`, `do`, `repeat`) → loop end (`endwhile`, the closing `while`,
    /// `endrepeat`); and the reverse.
    pub loop_end: HashMap<usize, usize>,
    pub loop_head: HashMap<usize, usize>,
    /// `break`/`continue` line → the head of the loop it belongs to.
    pub loop_of: HashMap<usize, usize>,
    /// Closing `while` lines of do-while loops (as opposed to `while` heads).
    pub do_tail: std::collections::HashSet<usize>,
}

#[derive(Debug)]
struct Open {
    label: OLabel,
    keyword: OKeyword,
    line: usize,
    span: Span,
    /// For an if chain, the last `if`/`elseif` line whose `next_branch` is not yet known, and
    /// all lines of the chain.
    chain: Vec<usize>,
}

/// Scans the program's O-words. Mismatched statements are errors naming the line.
pub fn scan(prog: &Program) -> (Flow, Vec<Diagnostic>) {
    let mut flow = Flow::default();
    let mut diags = Vec::new();
    let mut stack: Vec<Open> = Vec::new();
    for (li, line) in prog.lines().iter().enumerate() {
        let Some((ow, span)) = prog.line_items(line).iter().find_map(|it| match it.kind {
            ItemKind::OWord(i) => Some((i, it.span)),
            _ => None,
        }) else {
            continue;
        };
        flow.stmt.insert(li, (ow, span));
        let o = prog.oword(ow);
        let label = o.label.clone();
        let find = |stack: &Vec<Open>, kws: &[OKeyword]| {
            stack
                .iter()
                .rposition(|s| s.label == label && kws.contains(&s.keyword))
        };
        let mut mismatch = |what: &str| {
            diags.push(Diagnostic::error(
                span,
                format!("{label} {what} without a matching opening statement"),
            ));
        };
        match o.keyword {
            OKeyword::Sub => {
                if flow.subs.contains_key(&label) {
                    diags.push(Diagnostic::warning(
                        span,
                        format!("subroutine {label} is defined twice; the last definition is used"),
                    ));
                }
                flow.subs.insert(label.clone(), li);
                stack.push(Open {
                    label,
                    keyword: OKeyword::Sub,
                    line: li,
                    span,
                    chain: vec![],
                });
            }
            OKeyword::If | OKeyword::Do | OKeyword::Repeat => stack.push(Open {
                label,
                keyword: o.keyword,
                line: li,
                span,
                chain: vec![li],
            }),
            OKeyword::While => {
                // A `while` closes a pending `do` of the same label, else opens a loop.
                if stack
                    .last()
                    .is_some_and(|s| s.label == label && s.keyword == OKeyword::Do)
                {
                    let open = stack.pop().expect("checked non-empty");
                    flow.loop_end.insert(open.line, li);
                    flow.loop_head.insert(li, open.line);
                    flow.do_tail.insert(li);
                } else {
                    stack.push(Open {
                        label,
                        keyword: OKeyword::While,
                        line: li,
                        span,
                        chain: vec![li],
                    });
                }
            }
            OKeyword::Elseif | OKeyword::Else => match stack.last_mut() {
                Some(top) if top.label == label && top.keyword == OKeyword::If => {
                    let prev = *top.chain.last().expect("chain starts with its if");
                    flow.next_branch.insert(prev, li);
                    top.chain.push(li);
                }
                _ => mismatch(if o.keyword == OKeyword::Else {
                    "else"
                } else {
                    "elseif"
                }),
            },
            OKeyword::Endif => match stack.last() {
                Some(top) if top.label == label && top.keyword == OKeyword::If => {
                    let open = stack.pop().expect("checked non-empty");
                    let last = *open.chain.last().expect("chain starts with its if");
                    flow.next_branch.insert(last, li);
                    for l in open.chain {
                        flow.endif.insert(l, li);
                    }
                }
                _ => mismatch("endif"),
            },
            OKeyword::Endwhile | OKeyword::Endrepeat => {
                let head = if o.keyword == OKeyword::Endwhile {
                    OKeyword::While
                } else {
                    OKeyword::Repeat
                };
                match stack.last() {
                    Some(top) if top.label == label && top.keyword == head => {
                        let open = stack.pop().expect("checked non-empty");
                        flow.loop_end.insert(open.line, li);
                        flow.loop_head.insert(li, open.line);
                    }
                    _ => mismatch(if head == OKeyword::While {
                        "endwhile"
                    } else {
                        "endrepeat"
                    }),
                }
            }
            OKeyword::Endsub => match stack.last() {
                Some(top) if top.label == label && top.keyword == OKeyword::Sub => {
                    let open = stack.pop().expect("checked non-empty");
                    flow.sub_end.insert(open.line, li);
                }
                _ => mismatch("endsub"),
            },
            OKeyword::Break | OKeyword::Continue => {
                match find(&stack, &[OKeyword::While, OKeyword::Do, OKeyword::Repeat]) {
                    Some(i) => {
                        flow.loop_of.insert(li, stack[i].line);
                    }
                    None => diags.push(Diagnostic::error(
                        span,
                        format!("{label} break/continue outside a loop with that label"),
                    )),
                }
            }
            OKeyword::Call | OKeyword::Return => {}
        }
    }
    for open in stack {
        let what = match open.keyword {
            OKeyword::Sub => "endsub",
            OKeyword::If => "endif",
            OKeyword::While => "endwhile",
            OKeyword::Do => "while",
            _ => "endrepeat",
        };
        diags.push(Diagnostic::error(
            open.span,
            format!(
                "{} is never closed: expected '{} {what}'",
                open.label, open.label
            ),
        ));
    }
    (flow, diags)
}
