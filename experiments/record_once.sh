# Sourced by the experiment scripts: `record_once DIR ARGS...` runs `$T record ARGS...`
# into DIR unless DIR exists. It records into DIR.part and renames it when the run
# finished, so a killed script leaves no folder that its next run would take for a
# finished one. Needs T (the pepcrl-tools executable).
record_once() {
  local d=$1
  shift
  [ -d "$d" ] && return
  rm -rf "$d.part"
  $T record "$@" --out "$d.part" > /dev/null && mv "$d.part" "$d"
}
