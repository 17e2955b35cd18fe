"""Each specialised kernel's cold compile [s], for the line a compile prints (ringsumo._jit._CompileNotice).
Written by ``python benchmarks/bench_compile.py --write-estimates`` (the median over the choices it compiled);
do not edit by hand."""

ESTIMATES: dict[str, float] = {}
