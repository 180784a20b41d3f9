#!/usr/bin/env bash
# Install scanhead on the industrial PC (Debian, run as root from a checkout).
#   deploy/install.sh            install or upgrade in place; profiles in /etc are kept
set -euo pipefail
src=$(cd "$(dirname "$0")/.." && pwd)
prefix=/opt/scanhead

id scanhead >/dev/null 2>&1 || useradd --system --home /var/lib/scanhead --shell /usr/sbin/nologin scanhead
install -d -o scanhead -g scanhead /var/lib/scanhead
install -d "$prefix" /etc/scanhead

# GenICam cameras: Aravis (its GObject typelib) at run time; PyGObject (in the runtime lock) builds from
# source against the GObject-introspection and cairo headers. docs/cameras.md.
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq gir1.2-aravis-0.8 aravis-tools \
  libgirepository1.0-dev libcairo2-dev pkg-config

rsync -a --delete --exclude .venv --exclude .git --exclude out "$src/" "$prefix/src/"
[ -x "$prefix/.venv/bin/python" ] || python3.11 -m venv "$prefix/.venv"
# Exactly the locked, hash-checked versions (requirements/README.md), then the product itself built
# with the locked setuptools: nothing is resolved on the PC.
"$prefix/.venv/bin/pip" install --quiet --no-deps --require-hashes -r "$prefix/src/requirements/requirements-runtime.lock"
"$prefix/.venv/bin/pip" install --quiet --no-deps --no-build-isolation --force-reinstall "$prefix/src"

# Profiles: first install copies the shipped ones; later installs never overwrite
# what the service engineer changed on site.
[ -d /etc/scanhead/profiles ] || cp -a "$prefix/src/profiles" /etc/scanhead/profiles
# The web pages' service users (scanhead web-user --station grinder USER, as root): hashes only, readable by
# the service's group, never by other users
[ -f /etc/scanhead/web-users.toml ] || install -m 0640 -o root -g scanhead /dev/null /etc/scanhead/web-users.toml

install -m 0644 "$src/deploy/udev/90-scanhead.rules" /etc/udev/rules.d/
udevadm control --reload-rules && udevadm trigger || true
# GigE: socket buffers now and at boot; the cameras' NIC (edit its name first); the unit that waits for it.
install -m 0644 "$src/deploy/gige/90-scanhead-gige.conf" /etc/sysctl.d/ && sysctl -q --system || true
[ -f /etc/systemd/network/10-scanhead-cameras.network ] ||
  install -m 0644 "$src/deploy/gige/10-scanhead-cameras.network" /etc/systemd/network/
for unit in "$src"/deploy/systemd/*.service "$src"/deploy/can/*.service "$src"/deploy/gige/*.service; do
  [ -f "$unit" ] && install -m 0644 "$unit" /etc/systemd/system/
done
systemctl daemon-reload
systemctl enable scanhead.service
echo "installed; start with: systemctl start scanhead"
