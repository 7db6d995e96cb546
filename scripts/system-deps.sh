#!/bin/sh
# Makes sure the Debian packages the tests drive for real are present:
#   chromium   - the browser for the end-to-end console tests (Playwright drives /usr/bin/chromium)
#   gpsd       - a real gpsd (and gpsfake) as a peer for the gpsd source and latency benchmarks
#   snmpd      - a real net-snmp agent as a peer for the SNMP ACU source (tests/snmp_agent.py)
#   mosquitto  - a real MQTT broker for the fleet publisher and view (tests/broker.py), with
#                openssl for the throw-away TLS certificates of its TLS test
# Installs them with apt when running as root; otherwise says what is missing and fails.
set -eu
missing=""
[ -x /usr/bin/chromium ] || missing="$missing chromium"
command -v gpsd >/dev/null 2>&1 || [ -x /usr/sbin/gpsd ] || missing="$missing gpsd"
command -v gpsfake >/dev/null 2>&1 || missing="$missing gpsd-clients"
[ -x /usr/sbin/snmpd ] || missing="$missing snmpd"
[ -x /usr/sbin/mosquitto ] || missing="$missing mosquitto"
command -v openssl >/dev/null 2>&1 || missing="$missing openssl"
[ -z "$missing" ] && exit 0
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "system-deps: installing$missing"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    # shellcheck disable=SC2086
    apt-get install -y -qq --no-install-recommends $missing fonts-dejavu-core >/dev/null
    # gpsd, snmpd and mosquitto are started by the tests themselves, never as system services.
    systemctl disable --now gpsd.socket gpsd.service snmpd.service mosquitto.service \
        >/dev/null 2>&1 || true
    exit 0
fi
echo "system-deps: missing Debian packages:$missing (run as root: apt-get install$missing)" >&2
exit 1
