# ringsumo: optimise an AV controller with the adjoint, validate it in SUMO (libsumo), headless.
#   docker build -f docker/Dockerfile -t ringsumo .
#   docker run --rm -v "$PWD/runs:/out" ringsumo                # full pipeline into ./runs/pipeline
#   docker run --rm -v "$PWD/runs:/out" ringsumo ringsumo pipeline --quick --out /out/quick
FROM python:3.11-slim
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 MPLBACKEND=Agg
WORKDIR /app
COPY pyproject.toml README.md ./
COPY ringsumo ./ringsumo
COPY optimizer ./optimizer
COPY sumo_nets ./sumo_nets
COPY docker/install.sh ./docker/install.sh
RUN bash docker/install.sh /app
VOLUME ["/out"]
CMD ["ringsumo", "pipeline", "--out", "/out/pipeline"]
