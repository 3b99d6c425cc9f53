#!/usr/bin/env bash
# Checks what `cmake --install` and `cpack -G DEB` make of a built tree:
# every file lands where the unit and the README say, the installed
# configuration is valid for the installed navd, sysusers and tmpfiles give
# the user and directories (applied to a scratch root), the unit verifies
# and its exposure (systemd-analyze security --offline) is at most 2.0, and
# the .deb lists the same files with its conffile, maintainer scripts and
# library dependencies.
# Usage: check_install.sh BUILD_DIR
set -euo pipefail
build=$(cd "$1" && pwd)

for tool in systemd-analyze systemd-sysusers systemd-tmpfiles cpack dpkg-deb dpkg-shlibdeps file; do
  command -v "$tool" >/dev/null || { echo "skipped: $tool is missing (tools/setup.sh installs it)"; exit 77; }
done

tmp=$(mktemp -d /tmp/navd-install-XXXXXX)
trap 'rm -rf "$tmp"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }

root=$tmp/root
DESTDIR=$root cmake --install "$build" --prefix /usr >"$tmp/install.log" || { cat "$tmp/install.log"; fail "cmake --install"; }

unit=lib/systemd/system/navd.service
files=(
  usr/bin/navd usr/bin/navctl usr/bin/navmap usr/bin/nomad-sim
  "$unit" usr/lib/sysusers.d/navd.conf usr/lib/tmpfiles.d/navd.conf usr/lib/udev/rules.d/60-navd.rules
  etc/navd/navd.yaml
  usr/share/navd/cameras/nomad-camera.yaml
  usr/share/navd/worlds/corridor.yaml usr/share/navd/worlds/l_corner.yaml usr/share/navd/worlds/building_loop.yaml
  usr/share/doc/navd/README.md usr/share/doc/navd/copyright usr/share/doc/navd/changelog.Debian.gz
  usr/share/man/man8/navd.8.gz usr/share/man/man1/navctl.1.gz usr/share/man/man1/navmap.1.gz
  usr/share/man/man1/nomad-sim.1.gz
)
for f in "${files[@]}"; do [ -f "$root/$f" ] || fail "cmake --install did not install /$f"; done
for b in navd navctl navmap nomad-sim; do [ -x "$root/usr/bin/$b" ] || fail "/usr/bin/$b is not executable"; done
[ ! -e "$root/usr/bin/navbench" ] || fail "navbench is a developer's tool and is not installed"

# The unit runs what was installed, with the installed configuration.
grep -qx 'ExecStart=/usr/bin/navd --config /etc/navd/navd.yaml' "$root/$unit" || fail "the unit's ExecStart"
"$root/usr/bin/navd" --config "$root/etc/navd/navd.yaml" --check-config >/dev/null ||
  fail "the installed /etc/navd/navd.yaml is refused by the installed navd"
for b in navd navctl navmap nomad-sim; do
  "$root/usr/bin/$b" --help >/dev/null || fail "/usr/bin/$b --help"
done

# sysusers and tmpfiles on a scratch root: the user, its group, the directories.
sys=$tmp/sys
mkdir -p "$sys/etc"
touch "$sys/etc/passwd" "$sys/etc/group" "$sys/etc/shadow" "$sys/etc/gshadow"
systemd-sysusers --root="$sys" "$root/usr/lib/sysusers.d/navd.conf" >/dev/null 2>&1 || fail "systemd-sysusers"
entry=$(grep '^navd:' "$sys/etc/passwd") || fail "sysusers made no navd user"
[[ $entry =~ ^navd:x:([0-9]+):([0-9]+):[^:]*:/var/lib/navd:/usr/sbin/nologin$ ]] || fail "navd's passwd entry: $entry"
uid=${BASH_REMATCH[1]} gid=${BASH_REMATCH[2]}
grep -q "^navd:x:$gid:" "$sys/etc/group" || fail "sysusers made no navd group with gid $gid"
systemd-tmpfiles --root="$sys" --create "$root/usr/lib/tmpfiles.d/navd.conf" || fail "systemd-tmpfiles"
for d in run/navd var/lib/navd; do
  [ "$(stat -c '%a %u %g' "$sys/$d")" = "750 $uid $gid" ] || fail "/$d: $(stat -c '%a %u %g' "$sys/$d"), not 750 navd navd"
done

# The unit verifies without a word (ExecStart pointed at the installed navd,
# as verify looks for it on this machine) and is exposed at most 2.0.
sed "s|^ExecStart=/usr/bin/navd|ExecStart=$root/usr/bin/navd|" "$root/$unit" >"$tmp/navd.service"
verify=$(cd "$tmp" && systemd-analyze verify "$tmp/navd.service" 2>&1) || fail "systemd-analyze verify: $verify"
[ -z "$verify" ] || fail "systemd-analyze verify: $verify"
security=$(systemd-analyze security --offline=true --no-pager "$root/$unit" 2>&1) || true
exposure=$(sed -n 's/.*Overall exposure level for navd.service: \([0-9.]*\).*/\1/p' <<<"$security")
[ -n "$exposure" ] || fail "no exposure level in: $security"
awk -v e="$exposure" 'BEGIN { exit !(e <= 2.0) }' || fail "exposure $exposure > 2.0"
# And the settings the robot's safety case rests on, whatever the total.
for setting in 'PrivateNetwork=' 'RestrictAddressFamilies=~AF_(INET|INET6)' 'CapabilityBoundingSet=~CAP_SYS_ADMIN' \
  'CapabilityBoundingSet=~CAP_SYS_(NICE|RESOURCE)' 'NoNewPrivileges=' 'User=/DynamicUser=' 'ProtectSystem=' \
  'ProtectHome=' 'SystemCallFilter=~@mount' 'SystemCallFilter=~@raw-io' 'SystemCallFilter=~@module'; do
  grep -qF "✓ $setting " <<<"$security" || fail "systemd-analyze security does not pass $setting"
done
grep -q 'DevicePolicy=closed' "$root/$unit" || fail "the unit's device policy is not closed"
echo "exposure: $exposure"

# The package: the same files, the conffile, the scripts, the dependencies.
cpack -G DEB --config "$build/CPackConfig.cmake" -B "$tmp/pkg" >"$tmp/cpack.log" 2>&1 || {
  cat "$tmp/cpack.log"
  fail "cpack -G DEB"
}
debs=("$tmp"/pkg/navd_*.deb)
[ ${#debs[@]} -eq 1 ] && [ -f "${debs[0]}" ] || fail "cpack made no navd_*.deb"
deb=${debs[0]}
listing=$(dpkg-deb -c "$deb")
for f in "${files[@]}"; do grep -q " \./$f\$" <<<"$listing" || fail "the package lacks /$f"; done
[ "$(dpkg-deb -f "$deb" Package)" = navd ] || fail "package name"
depends=$(dpkg-deb -f "$deb" Depends)
for d in systemd libopencv-core libsystemd0 libstdc++6; do
  grep -q "$d" <<<"$depends" || fail "Depends lacks $d: $depends"
done
dpkg-deb -e "$deb" "$tmp/control"
[ "$(cat "$tmp/control/conffiles")" = /etc/navd/navd.yaml ] || fail "conffiles: $(cat "$tmp/control/conffiles")"
for s in postinst prerm postrm; do
  [ -x "$tmp/control/$s" ] || fail "no executable $s"
  sh -n "$tmp/control/$s" || fail "$s does not parse"
  ! grep -Eq 'systemctl[^#]*(enable|start)|deb-systemd-helper +enable' "$tmp/control/$s" || fail "$s enables or starts something"
done
grep -q 'systemd-sysusers /usr/lib/sysusers.d/navd.conf' "$tmp/control/postinst" || fail "postinst does not make the user"
grep -q 'systemd-tmpfiles --create /usr/lib/tmpfiles.d/navd.conf' "$tmp/control/postinst" || fail "postinst does not make the directories"
echo "ok: $(basename "$deb"), $(grep -c . <<<"$listing") entries"
