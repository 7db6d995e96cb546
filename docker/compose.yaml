# docker compose -f docker/compose.yaml up -d   (from the repository root)
services:
  satcompass:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    restart: unless-stopped
    ports:
      - "8000:8000"
    environment:
      # First start only: the admin password (otherwise a random one is printed to the log once).
      SATCOMPASS_ADMIN_PASSWORD: ${SATCOMPASS_ADMIN_PASSWORD:-}
    volumes:
      - satcompass-data:/var/lib/satcompass
      - ./satcompass.toml:/etc/satcompass/satcompass.toml:ro
    # Map the real devices; the names come from udev rules on the host (see docs/devices.md).
    devices:
      - /dev/ttyUSB0:/dev/ttyUSB0   # compass
      - /dev/ttyUSB1:/dev/ttyUSB1   # GPS
      - /dev/ttyUSB2:/dev/ttyUSB2   # ACU
    group_add:
      - dialout

volumes:
  satcompass-data:
