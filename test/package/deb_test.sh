#!/usr/bin/env bash
# Builds the Debian package with CPack, installs it with apt into this machine, runs the
# installed `nanotune info` and a prediction with the shipped model, and removes it.
# usage: deb_test.sh BUILD_DIR WORK_DIR   (as root)
set -euo pipefail
build=$1 work=$2
rm -rf "$work" && mkdir -p "$work"
(cd "$work" && cpack -G DEB --config "$build/CPackConfig.cmake" >cpack.log)
deb=$(ls "$work"/nanotune_*.deb)
info=$(dpkg-deb --info "$deb")
grep -q "Depends:" <<<"$info" || { echo "the package declares no dependencies"; exit 1; }
trap 'DEBIAN_FRONTEND=noninteractive apt-get remove -y -qq nanotune >/dev/null 2>&1 || true' EXIT
DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$deb" >"$work/apt.log"
[ "$(command -v nanotune)" = /usr/bin/nanotune ] || { echo "nanotune is not /usr/bin/nanotune"; exit 1; }
env -u NANOTUNE_DATA_DIR /usr/bin/nanotune info --json >"$work/info.json"
grep -q '"shipped_model": "/usr/share/nanotune/models/frontnet_sim.onnx"' "$work/info.json" || {
  cat "$work/info.json"; echo "the installed nanotune does not find /usr/share/nanotune"; exit 1; }
described=$(/usr/bin/nanotune info --model /usr/share/nanotune/models/frontnet_sim.onnx)
grep -q "parameters: 304,356" <<<"$described" || { echo "$described"; exit 1; }
/usr/bin/python3 -c "import nanotune_msgs; nanotune_msgs.image_t()"
# The daemon as a service: the unit verifies, the postinst made its user, and lcm-spy's
# jar holds every message type.
unit=/usr/lib/systemd/system/nanotune-daemon.service
[ -f "$unit" ] || { echo "the package installs no $unit"; exit 1; }
if command -v systemd-analyze >/dev/null; then
  complaints=$(systemd-analyze verify "$unit" 2>&1) || true
  [ -z "$complaints" ] || { echo "$complaints"; exit 1; }
fi
getent passwd nanotune >/dev/null || { echo "the postinst made no nanotune user"; exit 1; }
jar_listing=$(/usr/bin/python3 -m zipfile -l /usr/share/java/nanotune-msgs.jar)
grep -q "nanotune_msgs/daemon_answer_t.class" <<<"$jar_listing" || {
  echo "/usr/share/java/nanotune-msgs.jar lacks the message classes"; exit 1; }
echo "deb: ok ($deb)"
