//! The optimizer's compute budget counts SLP iterations, not seconds: a result depends on its
//! input alone, never on the machine's load.

use feedopt::geom::passes::PassClass;
use feedopt::geom::path::{Path, PathSettings, Piece};
use feedopt::limits::Limits;
use feedopt::optim::{self, OptimError, OptimSettings, PassResult};

fn path() -> Path {
    Path::new(
        vec![
            Piece::line([0.0, 0.0], [20.0, 0.0]),
            Piece::arc([20.0, 1.0], 1.0, -std::f64::consts::FRAC_PI_2, 3.0),
        ],
        PathSettings::default(),
    )
}

fn run(budget: usize) -> Result<PassResult, OptimError> {
    let settings = OptimSettings {
        max_pass_iterations: budget,
        ..OptimSettings::default()
    };
    optim::optimize_pass(
        &path(),
        0.0,
        PassClass::Roughing,
        &Limits::default(),
        None,
        &settings,
    )
}

/// Everything but the compute times.
fn without_times(r: &PassResult) -> String {
    let mut r = r.clone();
    r.compute_time_s = 0.0;
    r.lp_time_s = 0.0;
    r.windows.iter_mut().for_each(|w| w.lp_time_s = 0.0);
    serde_json::to_string(&r).unwrap()
}

#[test]
fn the_budget_is_an_iteration_count() {
    let free = run(usize::MAX).unwrap();
    let spent = free.slp_iterations();
    assert!(spent > 10, "{spent} iterations");
    // Exactly enough: the same result, bit for bit.
    let exact = run(spent).unwrap();
    assert_eq!(without_times(&exact), without_times(&free));
    // One short: the same error every time, at the same place.
    let short = run(spent - 1).unwrap_err();
    assert!(
        matches!(short, OptimError::IterationBudget { budget, .. } if budget == spent - 1),
        "{short}"
    );
    assert_eq!(run(spent - 1).unwrap_err(), short);
    assert!(
        short.to_string().starts_with(&format!(
            "iteration budget of {} SLP iterations spent at s = ",
            spent - 1
        )),
        "{short}"
    );
}
