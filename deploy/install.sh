#!/usr/bin/env bash
# Install lidarloc on a robot from this checkout. Idempotent: run it again to upgrade.
#
#   sudo deploy/install.sh [--enable]            install, and with --enable start it at boot and now
#   deploy/install.sh --dry-run                  print what it would do, change nothing
#   DESTDIR=/tmp/stage deploy/install.sh         stage every file under /tmp/stage (no root needed;
#                                                no user is created, no service is reloaded)
#
# What it does:
#   * /opt/lidarloc/venv: a virtual environment (python3 -m venv) with lidarloc pip-installed
#     from this checkout (a copy, not an editable install: the checkout may go away);
#   * the system user lidarloc, in group dialout (systemd-sysusers, or useradd without it);
#   * /etc/systemd/system/lidarloc.service, /etc/udev/rules.d/99-lidar.rules,
#     /etc/sysusers.d/lidarloc.conf, /opt/lidarloc/share/{README.md,fleet-router.json5};
#   * /etc/lidarloc/lidarloc.toml and /etc/lidarloc/zenoh/*.json5, never over an existing file
#     (a changed default is written beside it as FILE.new), and /etc/lidarloc/tls for the certs;
#   * systemctl daemon-reload, udevadm control --reload and a tty trigger, when systemd runs.
#
# Options:
#   --dry-run                 print the commands, run none
#   --enable                  systemctl enable --now (restart when already running)
#   --wheelhouse DIR          install from wheels in DIR only (a robot without internet)
#   --system-site-packages    let the venv see distribution packages (e.g. Debian's python3-numpy)
# Environment:
#   DESTDIR                   staging root (default: none, i.e. the live system)
#   PYTHON                    interpreter for the venv (default: python3; lidarloc needs >= 3.11)
#   LIDARLOC_PIP_ARGS         extra arguments for pip install, split on spaces
set -euo pipefail
# The venv must be readable by the lidarloc user whatever root's umask is; modes of the private
# files are set explicitly below.
umask 022

readonly PREFIX=/opt/lidarloc
readonly CONFDIR=/etc/lidarloc
SRC="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
readonly SRC DEPLOY="$SRC/deploy"

dry_run=0
enable=0
wheelhouse=""
venv_args=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --dry-run) dry_run=1 ;;
        --enable) enable=1 ;;
        --wheelhouse) [[ $# -ge 2 ]] || { echo "install.sh: --wheelhouse needs a directory" >&2; exit 2; }
                      wheelhouse="$2"; shift ;;
        --system-site-packages) venv_args+=(--system-site-packages) ;;
        -h|--help) sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
        *) echo "install.sh: unknown option: $1 (try --help)" >&2; exit 2 ;;
    esac
    shift
done

DESTDIR="${DESTDIR:-}"
DESTDIR="${DESTDIR%/}"
PYTHON="${PYTHON:-python3}"
read -r -a pip_args <<< "${LIDARLOC_PIP_ARGS:-}"
if [[ -n "$wheelhouse" ]]; then
    pip_args+=(--no-index --find-links "$wheelhouse")
fi
readonly VENV="$DESTDIR$PREFIX/venv"

say() { printf '%s\n' "$*"; }
# Every change goes through run, so that --dry-run shows exactly what would happen.
run() {
    printf '+ %s\n' "$*"
    if [[ $dry_run -eq 0 ]]; then "$@"; fi
}

# The live system only: ownership for the daemon's group, and services to reload.
live() { [[ -z "$DESTDIR" ]]; }

# Install a file we own outright (unit, rule): replaced on every run.
install_file() { # mode src dst
    run install -D -m "$1" "$2" "$DESTDIR$3"
}

# Install an operator-edited file: never overwritten. An unchanged copy is left alone; a changed
# one is kept and the new default goes beside it as .new for the operator to merge.
install_config() { # src dst
    local dst="$DESTDIR$2"
    if [[ -e "$dst" ]]; then
        if cmp -s "$1" "$dst"; then
            say "  $2 is up to date"
        else
            say "  $2 exists and was edited: kept; the new default is $2.new"
            run install -m 0640 "$1" "$dst.new"
            if live; then run chgrp lidarloc "$dst.new"; fi
        fi
        return
    fi
    run install -D -m 0640 "$1" "$dst"
    if live; then run chgrp lidarloc "$dst"; fi
}

for f in lidarloc.service 99-lidar.rules lidarloc.sysusers lidarloc.toml README.md \
         zenoh/fleet-client.json5 zenoh/cli-client.json5 zenoh/fleet-router.json5; do
    [[ -f "$DEPLOY/$f" ]] || { echo "install.sh: $DEPLOY/$f is missing: not a lidarloc checkout?" >&2; exit 1; }
done
if live && [[ $dry_run -eq 0 && $(id -u) -ne 0 ]]; then
    echo "install.sh: run as root (sudo), or stage with DESTDIR=DIR, or look with --dry-run" >&2
    exit 1
fi
if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
    echo "install.sh: $PYTHON is missing or older than Python 3.11 (set PYTHON=...)" >&2
    exit 1
fi

say "lidarloc: installing from $SRC${DESTDIR:+ into $DESTDIR}"

say "user:"
install_file 0644 "$DEPLOY/lidarloc.sysusers" /etc/sysusers.d/lidarloc.conf
if ! live; then
    say "  staged /etc/sysusers.d/lidarloc.conf; systemd-sysusers creates the user on the target"
elif command -v systemd-sysusers >/dev/null; then
    run systemd-sysusers /etc/sysusers.d/lidarloc.conf
elif ! id lidarloc >/dev/null 2>&1; then
    run useradd --system --user-group --groups dialout --home-dir /var/lib/lidarloc \
        --no-create-home --shell /usr/sbin/nologin --comment "lidarloc localisation daemon" lidarloc
else
    run usermod --append --groups dialout lidarloc
fi

say "virtual environment:"
if [[ -x "$VENV/bin/python" ]]; then
    say "  $PREFIX/venv exists: upgrading lidarloc in it"
else
    run "$PYTHON" -m venv "${venv_args[@]}" "$VENV"
fi
# --upgrade: a local directory is rebuilt and reinstalled, so a second run picks up new code.
run "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade \
    "${pip_args[@]}" "$SRC"

say "systemd unit, udev rule, documentation:"
install_file 0644 "$DEPLOY/lidarloc.service" /etc/systemd/system/lidarloc.service
install_file 0644 "$DEPLOY/99-lidar.rules" /etc/udev/rules.d/99-lidar.rules
install_file 0644 "$DEPLOY/README.md" "$PREFIX/share/README.md"
install_file 0644 "$DEPLOY/zenoh/fleet-router.json5" "$PREFIX/share/fleet-router.json5"

say "configuration:"
run install -d -m 0750 "$DESTDIR$CONFDIR" "$DESTDIR$CONFDIR/zenoh" "$DESTDIR$CONFDIR/tls"
if live; then
    run chgrp lidarloc "$CONFDIR" "$CONFDIR/zenoh" "$CONFDIR/tls"
fi
install_config "$DEPLOY/lidarloc.toml" "$CONFDIR/lidarloc.toml"
install_config "$DEPLOY/zenoh/fleet-client.json5" "$CONFDIR/zenoh/fleet-client.json5"
install_config "$DEPLOY/zenoh/cli-client.json5" "$CONFDIR/zenoh/cli-client.json5"
if [[ -z "$(ls -A "$DESTDIR$CONFDIR/tls" 2>/dev/null)" ]]; then
    say "  put fleet-ca.pem, robot.pem and robot.key (root:lidarloc 0640) in $CONFDIR/tls"
    say "  (deploy/README.md), or set zenoh.config_file = \"\" for a loopback-only robot"
fi

if command -v gpsd >/dev/null 2>&1; then
    say "warning: gpsd is installed and may grab the lidar's CP210x port; set USBAUTO=\"false\""
    say "         in /etc/default/gpsd or remove gpsd (see 99-lidar.rules)"
fi

say "activation:"
if ! live; then
    say "  staged only: nothing reloaded"
elif [[ ! -d /run/systemd/system ]]; then
    say "  systemd is not running here: reload it and udev on the target"
else
    run systemctl daemon-reload
    run udevadm control --reload
    run udevadm trigger --subsystem-match=tty --action=add
    if [[ $enable -eq 1 ]]; then
        run systemctl enable lidarloc.service
        run systemctl restart lidarloc.service
    else
        say "  start it with: systemctl enable --now lidarloc"
    fi
fi
say "done"
