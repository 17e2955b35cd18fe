# ringsumo: optimise an AV controller with the adjoint, validate it in SUMO (libsumo), headless.
#   docker build -f docker/Dockerfile -t ringsumo .
#   docker run --rm -v "$PWD/runs:/out" ringsumo                # full pipeline into ./runs/pipeline
#   docker run --rm -v "$PWD/runs:/out" ringsumo ringsumo pipeline --quick --out /out/quick
#   docker run --rm -v "$PWD/runs:/out" ringsumo python examples/energy_study.py --out /out/energy-study
# With the rl extra (stable-baselines3 and torch, for ringsumo.envs.sb3 and examples/rl_vs_adjoint.py), off by
# default; torch is installed as its CPU build (from TORCH_INDEX_URL, default PyTorch's CPU wheel index), never
# the multi-GB CUDA one, and the build fails if a CUDA torch ends up in the image (docker/install.sh):
#   docker build -f docker/Dockerfile --build-arg RL=1 -t ringsumo:rl .
#   docker run --rm ringsumo:rl python examples/rl_vs_adjoint.py --help
FROM python:3.11-slim
ARG RL=0
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 MPLBACKEND=Agg
WORKDIR /app
COPY pyproject.toml README.md ./
COPY ringsumo ./ringsumo
COPY optimizer ./optimizer
COPY sumo_nets ./sumo_nets
COPY examples ./examples
COPY docker/install.sh ./docker/install.sh
RUN if [ "$RL" = 1 ]; then extras=rl; else extras=""; fi \
    && TORCH_INDEX_URL="$TORCH_INDEX_URL" bash docker/install.sh /app "$extras"
VOLUME ["/out"]
CMD ["ringsumo", "pipeline", "--out", "/out/pipeline"]
