#!/usr/bin/env bash
# Development credentials for the SCFL services (mutual TLS + per-learner tokens), with openssl:
#
#   scripts/dev-certs.sh OUT_DIR [NAME...]     (default names: env federation learner-0 learner-1
#                                               learner-2 learner-3 driver, the compose services)
#
# Writes into OUT_DIR (created 0700; every file 0600, readable only by you):
#   ca.pem, ca.key          a fresh EC P-256 development CA (valid 30 days)
#   NAME.pem, NAME.key      a certificate per NAME signed by it: serverAuth + clientAuth (every
#                           process is both), subject alternative names NAME, localhost,
#                           127.0.0.1 and ::1
#   tokens                  the services' token table (--tokens): "driver TOKEN" and "learner-I
#                           TOKEN" for every NAME that is driver or learner-I
#   NAME.token              that principal's own token (--token-file), same names
# Tokens are 32 random bytes (openssl rand -hex 32). An existing OUT_DIR/ca.pem is refused: remove
# the folder to start over (old tokens and certificates stop working then). Not for production:
# use your organisation's CA and a secret store there.
set -euo pipefail

if [ $# -lt 1 ] || [ "$1" = "-h" ] || [ "$1" = "--help" ]; then
  sed -n '2,17p' "$0" | sed 's/^# \{0,1\}//'
  [ $# -lt 1 ] && exit 2 || exit 0
fi
out=$1
shift
names=("$@")
[ ${#names[@]} -eq 0 ] && names=(env federation learner-0 learner-1 learner-2 learner-3 driver)
command -v openssl >/dev/null || { echo "dev-certs.sh: openssl not found (apt-get install openssl)" >&2; exit 1; }
if [ -e "$out/ca.pem" ]; then
  echo "dev-certs.sh: $out/ca.pem exists; remove $out to make new credentials" >&2
  exit 1
fi
umask 077
mkdir -p "$out"
chmod 700 "$out"

openssl req -x509 -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 30 \
  -subj "/O=scfl dev/CN=scfl dev CA" -keyout "$out/ca.key" -out "$out/ca.pem" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
  2>/dev/null

: > "$out/tokens"
echo "# scfl token table (PRINCIPAL TOKEN), made by scripts/dev-certs.sh" >> "$out/tokens"
serial=1
for name in "${names[@]}"; do
  case "$name" in
    *[!A-Za-z0-9._-]*|"") echo "dev-certs.sh: bad name \"$name\" (letters, digits, . _ -)" >&2; exit 2 ;;
  esac
  ext="$out/$name.ext"
  cat > "$ext" <<EOF
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth,clientAuth
subjectAltName=DNS:$name,DNS:localhost,IP:127.0.0.1,IP:::1
EOF
  openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -subj "/O=scfl dev/CN=$name" \
    -keyout "$out/$name.key" -out "$out/$name.csr" 2>/dev/null
  serial=$((serial + 1))
  openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -set_serial "$serial" \
    -days 30 -sha256 -extfile "$ext" -out "$out/$name.pem" 2>/dev/null
  rm -f "$out/$name.csr" "$ext"
  case "$name" in
    driver|learner-[0-9]*)
      token=$(openssl rand -hex 32)
      echo "$name $token" >> "$out/tokens"
      echo "$token" > "$out/$name.token"
      ;;
  esac
done
echo "dev-certs.sh: wrote the CA, ${#names[@]} certificates and the tokens into $out" >&2
