#!/usr/bin/env bash
# Checks the Debian package as it would land on a cell PC, in a scratch root: the files and
# their modes, stripped binaries that run, Depends naming the OpenCV 4.6 runtime libraries
# hpd links (and no -dev package), the conffile, the maintainer scripts' effects (users,
# groups and folders with their owners and modes, from the package's own sysusers.d and
# tmpfiles.d), the units the same as those systemd/verify.sh checks, and their
# `systemd-analyze security` exposure.
# Usage: scripts/test-deb.sh [--profile release|debug]   (make test: debug)
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
profile=debug
if [ "${1:-}" = --profile ]; then profile="${2:?--profile needs release or debug}"; fi
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
fail() { echo "test-deb: FAIL: $*" >&2; exit 1; }

deb=$("$root/scripts/build-deb.sh" --profile "$profile" --out "$tmp/out")
echo "test-deb: $(basename "$deb")"

depends=$(dpkg-deb -f "$deb" Depends)
for lib in libopencv-core406 libopencv-calib3d406 libopencv-imgproc406 libopencv-videoio406 libopencv-contrib406 libc6 systemd fonts-dejavu-core; do
    grep -q "$lib" <<< "$depends" || fail "Depends lacks $lib: $depends"
done
if grep -q -- "-dev" <<< "$depends"; then fail "Depends names a -dev package: $depends"; fi
[ "$(dpkg-deb -f "$deb" Package)" = hpreach ] || fail "package name"
dpkg-deb --ctrl-tarfile "$deb" | tar -xO ./conffiles | grep -qx /etc/hpreach/hpd.toml \
    || fail "/etc/hpreach/hpd.toml is not a conffile"

R="$tmp/root"
mkdir -p "$R"
dpkg -x "$deb" "$R"
for f in usr/bin/hpd usr/bin/hpctl usr/bin/hp-learner \
    lib/systemd/system/hpd.service lib/systemd/system/hp-learner.service \
    lib/systemd/system/hpreach.target usr/lib/sysusers.d/hpreach.conf \
    usr/lib/tmpfiles.d/hpreach.conf etc/hpreach/hpd.toml \
    usr/share/hpreach/ur3_needle.safetensors usr/share/doc/hpreach/README.md \
    usr/share/doc/hpreach/copyright; do
    [ -f "$R/$f" ] || fail "missing /$f"
done
for b in hpd hpctl hp-learner; do
    if readelf -S "$R/usr/bin/$b" | grep -q '\.debug_info'; then fail "/usr/bin/$b is not stripped"; fi
    "$R/usr/bin/$b" --help > /dev/null || fail "/usr/bin/$b --help"
done
# Every file a unit names is in the package.
for u in hpd hp-learner; do
    for p in $(grep -o '/usr/[^ ]*' "$R/lib/systemd/system/$u.service" | sort -u); do
        [ -e "$R$p" ] || fail "$u.service names $p, which the package does not ship"
    done
    doc=$(sed -n 's#^Documentation=file://##p' "$R/lib/systemd/system/$u.service")
    [ -f "$R$doc" ] || fail "$u.service's Documentation $doc is not shipped"
done

# The maintainer scripts' effects, in the scratch root.
dpkg-deb --ctrl-tarfile "$deb" | tar -xO ./postinst | grep -q 'systemd-sysusers /usr/lib/sysusers.d/hpreach.conf' \
    || fail "postinst does not create the users"
mkdir -p "$R/etc"
systemd-sysusers --root="$R" "$R/usr/lib/sysusers.d/hpreach.conf" > /dev/null 2>&1
systemd-tmpfiles --root="$R" --create "$R/usr/lib/tmpfiles.d/hpreach.conf"
grep -q '^hpreach:' "$R/etc/passwd" || fail "no hpreach user"
uid=$(awk -F: '$1 == "hpreach" {print $3}' "$R/etc/passwd")
gid=$(awk -F: '$1 == "hpreach" {print $3}' "$R/etc/group")
ops=$(awk -F: '$1 == "hpreach-operators" {print $3}' "$R/etc/group")
[ "$(awk -F: '$1 == "hpreach" {print $4}' "$R/etc/passwd")" = "$gid" ] || fail "hpreach's primary group is not hpreach"
grep -q '^hpreach-operators:.*hpreach' "$R/etc/group" || fail "hpd is not in hpreach-operators"
check_dir() { # path mode uid gid
    [ "$(stat -c '%a %u %g' "$R$1")" = "$2 $3 $4" ] \
        || fail "$1 is $(stat -c '%a %u %g' "$R$1"), want $2 $3 $4"
}
check_dir /run/hpreach 2750 "$uid" "$ops"
check_dir /var/log/hpreach 2750 "$uid" "$ops"
check_dir /var/lib/hpreach 750 "$uid" "$gid"
check_dir /run/hpreach-ipc 750 "$uid" "$gid"
check_dir /etc/hpreach 750 0 "$gid"

# The units, sysusers and tmpfiles entries are the ones systemd/verify.sh checks (make test
# runs it too), byte for byte.
for pair in hpd.service:lib/systemd/system/hpd.service \
    hp-learner.service:lib/systemd/system/hp-learner.service \
    hpreach.target:lib/systemd/system/hpreach.target \
    sysusers.d/hpreach.conf:usr/lib/sysusers.d/hpreach.conf \
    tmpfiles.d/hpreach.conf:usr/lib/tmpfiles.d/hpreach.conf; do
    cmp -s "$root/systemd/${pair%%:*}" "$R/${pair#*:}" \
        || fail "/${pair#*:} differs from systemd/${pair%%:*}, which verify.sh checks"
done

# Exposure (0 = locked down, 10 = unprotected); the README quotes these.
for u in hpd hp-learner; do
    score=$(systemd-analyze security --offline=true --root="$R" "/lib/systemd/system/$u.service" 2>/dev/null \
        | sed -n 's/.*Overall exposure level for [^:]*: \([0-9.]*\).*/\1/p')
    echo "test-deb: systemd-analyze security $u.service: $score"
    systemd-analyze security --offline=true --root="$R" --threshold=25 \
        "/lib/systemd/system/$u.service" > /dev/null 2>&1 || fail "$u.service exposure $score is over 2.5"
done
echo "test-deb: ok"
