"""Each specialised kernel's cold compile [s], for the line a compile prints (ringsumo._jit._CompileNotice).
Written by ``python benchmarks/bench_compile.py --write-estimates`` (the median over the choices it compiled);
do not edit by hand."""

ESTIMATES: dict[str, float] = {
    "accelerations_at": 1.1,
    "advance_with": 0.5,
    "command_speeds": 0.2,
    "env_step": 3.1,
    "fit_kernel": 3.6,
    "forward": 3.6,
    "gaps": 0.3,
    "horizon_loss": 2.2,
    "loss_and_grad_rings": 6.5,
    "partials_at": 1.1,
    "rollout": 1.6,
    "soa_env_step": 3.6,
    "soa_loss": 2.2,
}
