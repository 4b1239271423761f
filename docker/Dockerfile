# Crease service image: build the binary, take libonnxruntime from the PyPI wheel, run as non-root.
# Build from the repository root: docker build -f docker/Dockerfile -t crease .

FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src src
COPY benches benches
COPY examples examples
COPY tests tests
COPY openapi openapi
RUN cargo build --release --locked --bin crease

FROM python:3.11-slim-bookworm AS ort
RUN pip install --no-cache-dir onnxruntime==1.31.1 \
 && cp "$(python -c 'import onnxruntime, os; print(os.path.dirname(onnxruntime.__file__))')/capi/libonnxruntime.so.1.31.1" /libonnxruntime.so

FROM debian:bookworm-slim
# hadolint ignore=DL3008
RUN apt-get update \
 && apt-get install -y --no-install-recommends ca-certificates libstdc++6 \
 && rm -rf /var/lib/apt/lists/* \
 && useradd --system --uid 10001 --home-dir /var/lib/crease crease \
 && mkdir -p /var/lib/crease \
 && chown crease /var/lib/crease
COPY --from=build /src/target/release/crease /usr/local/bin/crease
COPY --from=ort /libonnxruntime.so /opt/crease/lib/libonnxruntime.so
COPY models /opt/crease/models
ENV ORT_DYLIB_PATH=/opt/crease/lib/libonnxruntime.so \
    CREASE_MODELS=/opt/crease/models \
    CREASE_ADDR=0.0.0.0:8080 \
    CREASE_DATA_DIR=/var/lib/crease
USER 10001
EXPOSE 8080
VOLUME ["/var/lib/crease"]
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 CMD ["crease", "probe", "http://127.0.0.1:8080/healthz"]
ENTRYPOINT ["crease"]
CMD ["serve"]
