#!/bin/sh
# Checks the systemd units, sysusers and tmpfiles entries of hpreach.
# Usage: systemd/verify.sh   (from anywhere; needs systemd-analyze, systemd-sysusers,
# systemd-tmpfiles). The binaries need not be installed: ExecStart paths are pointed at
# the built ones (target/release, else target/debug) or at /bin/true in a copy of the units.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/.." && pwd)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

bin_of() {
    for p in "$root/target/release/$1" "$root/target/debug/$1"; do
        if [ -x "$p" ]; then echo "$p"; return; fi
    done
    echo /bin/true
}
hpd=$(bin_of hpd)
learner=$(bin_of hp-learner)
for u in hpd.service hp-learner.service hpreach.target; do
    sed -e "s#/usr/local/bin/hpd#$hpd#" -e "s#/usr/local/bin/hp-learner#$learner#" \
        "$here/$u" > "$tmp/$u"
done

echo "systemd-analyze verify"
# verify prints problems on stderr and exits non-zero on errors; warnings fail too.
out=$(cd "$tmp" && SYSTEMD_LOG_LEVEL=warning systemd-analyze verify --man=no \
    ./hpreach.target ./hpd.service ./hp-learner.service 2>&1) || { echo "$out"; exit 1; }
if [ -n "$out" ]; then
    # Missing users/groups are expected before sysusers ran; anything else is a failure.
    filtered=$(echo "$out" | grep -v -e "Failed to resolve user" -e "Failed to resolve group" \
        -e "hpreach-operators" -e "User=hpreach" -e "Group=hpreach" || true)
    if [ -n "$filtered" ]; then echo "$filtered"; exit 1; fi
fi

echo "systemd-sysusers (into a scratch root)"
mkdir -p "$tmp/root/etc"
systemd-sysusers --root="$tmp/root" "$here/sysusers.d/hpreach.conf"
grep -q '^hpreach:' "$tmp/root/etc/passwd"
grep -q '^hpreach-operators:.*hpreach' "$tmp/root/etc/group"

echo "systemd-tmpfiles (into a scratch root)"
systemd-tmpfiles --root="$tmp/root" --create "$here/tmpfiles.d/hpreach.conf"
test -d "$tmp/root/run/hpreach-ipc"
test -d "$tmp/root/var/lib/hpreach"

echo "hpd --check-config on the shipped hpd.toml"
if [ "$hpd" != /bin/true ]; then
    "$hpd" --config "$here/hpd.toml" --check-config > /dev/null
fi
echo "systemd: ok"
