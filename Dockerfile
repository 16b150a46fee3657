# One image for every deckland service (docker-compose.yml runs one container per process).
# The airborne services need only the base dependencies; the image carries the ground extras too (ground station,
# recorder) so one image serves the whole SIL.
FROM python:3.11-slim-bookworm
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY deckland ./deckland
COPY shared ./shared
COPY services ./services
COPY groundstation ./groundstation
RUN pip install '.[ground]' && useradd --system --create-home deckland && mkdir -p /var/lib/deckland/logs \
    && chown -R deckland /var/lib/deckland
USER deckland
WORKDIR /var/lib/deckland
ENTRYPOINT []
CMD ["deckland", "--help"]
