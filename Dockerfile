# Coordinator and worker in one small image.
#
#   docker build -t skate:local .                        # a machine that can pull rust:1.95-bookworm
#   deploy/builder/make-image.sh && \
#   docker build --build-arg BUILDER_IMAGE=skate-builder:bookworm -t skate:local .   # no registry
#
# Stage 1 builds statically linked binaries (glibc's static libc, `crt-static`); stage 2 is
# `scratch` with the binaries, the configs, a non-root user and a /data volume, so the runtime
# image pulls nothing and holds no shell or package manager.
#   docker run -v skate-data:/data -p 8080:8080 --env-file deploy/skate.env skate:local
#   docker run --env-file deploy/skate.env --entrypoint worker skate:local --url http://HOST:8080
ARG BUILDER_IMAGE=rust:1.95-bookworm

FROM ${BUILDER_IMAGE} AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY crates crates
COPY migrations migrations
COPY configs configs
COPY tests tests
# No debug info and stripped symbols in the image (the workspace's release profile keeps line
# tables for profiling; here they would triple the image).
ENV CARGO_TERM_COLOR=never \
    CARGO_PROFILE_RELEASE_DEBUG=false \
    CARGO_PROFILE_RELEASE_STRIP=symbols \
    RUSTFLAGS="-C target-feature=+crt-static"
# --target makes RUSTFLAGS apply to the binaries only, not to build scripts and proc macros.
RUN cargo build --release --locked --target x86_64-unknown-linux-gnu \
        -p skate-coordinator --bin coordinator \
        -p skate-worker --bin worker \
        -p skate-trainer --bin skate-train \
        -p skate-analysis --bin skate-analyze \
 && mkdir -p /out/bin /out/data /out/tmp \
 && for b in coordinator worker skate-train skate-analyze; do \
        cp target/x86_64-unknown-linux-gnu/release/$b /out/bin/; \
    done \
 && chmod 1777 /out/tmp \
 && printf 'skate:x:10001:10001:skate:/data:/sbin/nologin\n' > /out/passwd \
 && printf 'skate:x:10001:\n' > /out/group

FROM scratch
COPY --from=build /out/bin/ /usr/local/bin/
COPY --from=build /out/passwd /etc/passwd
COPY --from=build /out/group /etc/group
COPY --from=build /src/configs /etc/skate/configs
COPY --from=build --chown=10001:10001 /out/data /data
COPY --from=build --chown=10001:10001 /out/tmp /tmp
USER 10001:10001
WORKDIR /data
VOLUME ["/data"]
ENV PATH=/usr/local/bin \
    SKATE_URL=http://127.0.0.1:8080 \
    RUST_LOG=info
EXPOSE 8080
HEALTHCHECK --interval=5s --timeout=3s --start-period=10s --retries=3 \
    CMD ["/usr/local/bin/coordinator", "health"]
ENTRYPOINT ["/usr/local/bin/coordinator"]
CMD ["serve", "--db", "/data/coordinator.db", "--bind", "0.0.0.0:8080"]
