# cohort on Debian 12 with the same apt packages as the README commands
# (docker build -f docker/Dockerfile -t cohort .); Singularity/Apptainer users run the same image.
FROM debian:12
COPY scripts/packages.txt /tmp/packages.txt
RUN apt-get update \
 && grep -v '^\s*#' /tmp/packages.txt | grep -v '^\s*$' | xargs apt-get install -y --no-install-recommends \
 && rm -rf /var/lib/apt/lists/*
COPY . /src/cohort
RUN cmake -S /src/cohort -B /src/cohort/build -G Ninja -DCMAKE_BUILD_TYPE=Release -DCOHORT_BUILD_TESTS=OFF \
 && cmake --build /src/cohort/build -j"$(nproc)" \
 && cmake --install /src/cohort/build --prefix /usr/local
WORKDIR /data
ENTRYPOINT ["cohort"]
