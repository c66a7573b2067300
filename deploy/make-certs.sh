#!/usr/bin/env bash
# Make a fleet certificate authority and one certificate per identity, for Zenoh TLS with mutual authentication.
#
#   deploy/make-certs.sh [-o DIR] [-d DAYS] [-s SAN]... NAME...
#
# DIR (default ./certs) receives ca.pem, ca.key and, for each NAME, NAME.pem and NAME.key; an existing CA in DIR
# is reused, so identities can be added later. Each certificate's common name is NAME: it is the identity the
# router's access-control policy matches (cert_common_names). Every certificate can serve (router) and connect
# (client); its subjectAltName holds DNS:NAME plus every -s SAN given (e.g. -s DNS:base.local -s IP:192.168.1.10),
# which must include the host name or address the robots use to reach the router, since clients check it.
# Keys are ECDSA P-256 in PKCS#8; private keys are written mode 0600.
set -euo pipefail

out=./certs
days=825
sans=()
usage() { sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit "${1:-0}"; }
while getopts "o:d:s:h" opt; do
  case "$opt" in
    o) out=$OPTARG ;;
    d) days=$OPTARG ;;
    s) sans+=("$OPTARG") ;;
    h) usage 0 ;;
    *) usage 2 ;;
  esac
done
shift $((OPTIND - 1))
[ "$#" -ge 1 ] || { echo "make-certs.sh: give at least one NAME (a robot, the router, an operator)" >&2; exit 2; }
command -v openssl >/dev/null || { echo "make-certs.sh: openssl is not installed" >&2; exit 2; }
for name in "$@"; do
  [[ "$name" =~ ^[A-Za-z0-9_.-]+$ ]] || { echo "make-certs.sh: '$name': use letters, digits, '_', '.', '-'" >&2; exit 2; }
done

mkdir -p "$out"
umask 077
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

if [ ! -f "$out/ca.pem" ] || [ ! -f "$out/ca.key" ]; then
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/ca.key" 2>/dev/null
  cat >"$tmp/ca.cnf" <<CNF
[req]
distinguished_name = dn
prompt = no
x509_extensions = v3_ca
[dn]
CN = triform fleet CA
O = triform
[v3_ca]
basicConstraints = critical, CA:true, pathlen:0
keyUsage = critical, keyCertSign, cRLSign
subjectKeyIdentifier = hash
CNF
  openssl req -new -x509 -key "$out/ca.key" -days "$days" -sha256 -config "$tmp/ca.cnf" -out "$out/ca.pem"
  echo "made $out/ca.pem (fleet CA)"
fi

for name in "$@"; do
  alt="DNS:$name"
  for s in "${sans[@]+"${sans[@]}"}"; do alt="$alt,$s"; done
  cat >"$tmp/$name.cnf" <<CNF
[req]
distinguished_name = dn
prompt = no
[dn]
CN = $name
O = triform
[v3_leaf]
basicConstraints = critical, CA:false
keyUsage = critical, digitalSignature
extendedKeyUsage = serverAuth, clientAuth
subjectAltName = $alt
subjectKeyIdentifier = hash
authorityKeyIdentifier = keyid
CNF
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$out/$name.key" 2>/dev/null
  openssl req -new -key "$out/$name.key" -config "$tmp/$name.cnf" -out "$tmp/$name.csr"
  openssl x509 -req -in "$tmp/$name.csr" -CA "$out/ca.pem" -CAkey "$out/ca.key" -CAcreateserial \
    -CAserial "$out/ca.srl" -days "$days" -sha256 -extfile "$tmp/$name.cnf" -extensions v3_leaf \
    -out "$out/$name.pem" 2>/dev/null
  chmod 0644 "$out/$name.pem"
  echo "made $out/$name.pem (CN=$name, $alt)"
done
chmod 0644 "$out/ca.pem"
