"""Each specialised kernel's cold compile [s], for the line a compile prints (ringsumo._jit._CompileNotice).
Written by ``python benchmarks/bench_compile.py --write-estimates`` (the median over the choices it compiled);
do not edit by hand."""

ESTIMATES: dict[str, float] = {
    "accelerations_at": 1.8,
    "advance_with": 0.7,
    "command_speeds": 0.2,
    "env_step": 5.7,
    "fit_kernel": 4.5,
    "forward": 13.2,
    "gaps": 0.4,
    "horizon_loss": 3.0,
    "loss_and_grad_rings": 17.4,
    "partials_at": 2.4,
    "rollout": 2.1,
}
