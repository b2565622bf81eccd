#!/usr/bin/env bash
# Development credentials for the SCFL services (mutual TLS + a token per caller), with openssl,
# one credential per principal (issue 24):
#
#   scripts/dev-certs.sh OUT_DIR [NAME...]     (default names: env federation learner-0 learner-1
#                                               learner-2 learner-3 driver, the compose services)
#
# Writes into OUT_DIR (created 0700; every folder 0700, every file 0600, readable only by you):
#   ca/ca.pem, ca/ca.key    a fresh EC P-256 development CA (valid 30 days); ca.key only signs
#                           here and is never mounted into or given to any process
#   NAME/cert.pem, key.pem  NAME's own certificate (serverAuth + clientAuth; CN and a subject
#                           alternative name NAME, plus localhost, 127.0.0.1 and ::1) and key
#   NAME/ca.pem             a copy of the CA certificate (what NAME verifies its peers with)
#   NAME/token              for driver and learner-I: that principal's own token (--token-file)
#   NAME/tokens             for every NAME but driver: the token table as hashes only
#                           ("PRINCIPAL sha256:HEX", --tokens): a service recognises tokens and
#                           holds none
# so each process (container) is given its own folder and nothing else. Tokens are 32 random
# bytes (openssl rand -hex 32). An existing OUT_DIR/ca is refused: remove the folder to start
# over (old tokens and certificates stop working then). Not for production: use your
# organisation's CA and a secret store there.
set -euo pipefail

if [ $# -lt 1 ] || [ "$1" = "-h" ] || [ "$1" = "--help" ]; then
  sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//'
  [ $# -lt 1 ] && exit 2 || exit 0
fi
out=$1
shift
names=("$@")
[ ${#names[@]} -eq 0 ] && names=(env federation learner-0 learner-1 learner-2 learner-3 driver)
command -v openssl >/dev/null || { echo "dev-certs.sh: openssl not found (apt-get install openssl)" >&2; exit 1; }
if [ -e "$out/ca" ]; then
  echo "dev-certs.sh: $out/ca exists; remove $out to make new credentials" >&2
  exit 1
fi
for name in "${names[@]}"; do
  case "$name" in
    *[!A-Za-z0-9._-]*|""|ca|.|..)
      echo "dev-certs.sh: bad name \"$name\" (letters, digits, . _ -; not ca)" >&2; exit 2 ;;
  esac
done
umask 077
mkdir -p "$out/ca"
chmod 700 "$out" "$out/ca"

openssl req -x509 -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 30 \
  -subj "/O=scfl dev/CN=scfl dev CA" -keyout "$out/ca/ca.key" -out "$out/ca/ca.pem" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
  2>/dev/null

# The tokens first: every service's table holds all of their hashes.
declare -A tokens
table="# scfl token table, hashes only (PRINCIPAL sha256:HEX), made by scripts/dev-certs.sh"
for name in "${names[@]}"; do
  case "$name" in
    driver|learner-[0-9]*)
      tokens[$name]=$(openssl rand -hex 32)
      hash=$(printf '%s' "${tokens[$name]}" | openssl dgst -sha256 -r | cut -d' ' -f1)
      table="$table"$'\n'"$name sha256:$hash"
      ;;
  esac
done

serial=1
for name in "${names[@]}"; do
  dir="$out/$name"
  mkdir -p "$dir"
  chmod 700 "$dir"
  ext="$dir/cert.ext"
  printf '%s\n' "basicConstraints=critical,CA:FALSE" "keyUsage=critical,digitalSignature" \
    "extendedKeyUsage=serverAuth,clientAuth" \
    "subjectAltName=DNS:$name,DNS:localhost,IP:127.0.0.1,IP:::1" > "$ext"
  openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/O=scfl dev/CN=$name" \
    -keyout "$dir/key.pem" -out "$dir/cert.csr" 2>/dev/null
  serial=$((serial + 1))
  openssl x509 -req -in "$dir/cert.csr" -CA "$out/ca/ca.pem" -CAkey "$out/ca/ca.key" \
    -set_serial "$serial" -days 30 -sha256 -extfile "$ext" -out "$dir/cert.pem" 2>/dev/null
  rm -f "$dir/cert.csr" "$ext"
  cp "$out/ca/ca.pem" "$dir/ca.pem"
  if [ -n "${tokens[$name]:-}" ]; then
    echo "${tokens[$name]}" > "$dir/token"
  fi
  if [ "$name" != driver ]; then
    printf '%s\n' "$table" > "$dir/tokens"
  fi
  chmod 600 "$dir"/*
done
chmod 600 "$out/ca"/*
echo "dev-certs.sh: wrote the CA and a folder per principal (${names[*]}) into $out" >&2
