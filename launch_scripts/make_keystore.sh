#!/usr/bin/env bash
# Makes a DDS Security keystore in the SROS2 layout with openssl only (no ROS install):
#
#   launch_scripts/make_keystore.sh DIR [ENCLAVE...]      # e.g. DIR /drill/agent /drill/attacker
#
#   DIR/private/identity_ca.key.pem, permissions_ca.key.pem   the two CAs' keys (keep secret)
#   DIR/public/identity_ca.cert.pem, permissions_ca.cert.pem  the two CA certificates
#   DIR/enclaves/governance.xml, governance.p7s               the domain governance
#   DIR/enclaves/<enclave>/{cert.pem,key.pem,identity_ca.cert.pem,permissions_ca.cert.pem,
#                           governance.p7s,permissions.xml,permissions.p7s}
#
# A node uses an enclave with ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce
# ROS_SECURITY_KEYSTORE=DIR and `--ros-args --enclave /drill/agent` (or
# ROS_SECURITY_ENCLAVE_OVERRIDE=/drill/agent).
# Governance (every domain 0..232): unauthenticated participants are refused, joining needs
# valid permissions (enable_join_access_control), discovery, liveliness and RTPS messages are
# encrypted, and every topic (rt/* first, then the rest: ros_discovery_info, services) has
# read and write access control and encrypted data and metadata.
# Permissions: the enclave's identity (subject CN=<enclave>) may publish and subscribe every
# topic in every domain, for VALID_DAYS (3650) days; its private key is not encrypted.
# Identities: ECDSA P-256 (prime256v1) keys in PKCS#8 PEM, certificates signed by the identity
# CA. Signed documents: S/MIME (`openssl smime -sign -text`, PEM), as SROS2 writes them and
# RustDDS and Fast DDS read them. Re-running with the same DIR keeps the CAs and the enclaves
# already there and adds the new ones (RZ_KEYSTORE_FORCE=1 remakes an enclave's files).
set -euo pipefail
DIR="${1:?usage: make_keystore.sh DIR [ENCLAVE...]}"; shift
DAYS="${VALID_DAYS:-3650}"
command -v openssl >/dev/null || { echo "make_keystore: openssl not found" >&2; exit 1; }
umask 077
mkdir -p "$DIR/private" "$DIR/public" "$DIR/enclaves"
say() { echo "make_keystore: $*" >&2; }

# A self-signed CA: DIR/private/NAME.key.pem + DIR/public/NAME.cert.pem (kept if present).
make_ca() {
  local name="$1" key="$DIR/private/$1.key.pem" cert="$DIR/public/$1.cert.pem"
  [ -f "$key" ] && [ -f "$cert" ] && return 0
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$key" 2>/dev/null
  openssl req -x509 -new -key "$key" -sha256 -days "$DAYS" -out "$cert" \
    -subj "/O=RobustZero/CN=rz_${name}" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,digitalSignature,keyCertSign,cRLSign"
  say "made CA $name"
}

# S/MIME-signs FILE.xml into FILE.p7s with the permissions CA.
sign() {
  openssl smime -sign -text -in "$1" -out "$2" -signer "$DIR/public/permissions_ca.cert.pem" \
    -inkey "$DIR/private/permissions_ca.key.pem"
}

governance_xml() {
  local rule expr rules=""
  for expr in 'rt/*' '*'; do
    rule="      <topic_rule>
        <topic_expression>$expr</topic_expression>
        <enable_discovery_protection>true</enable_discovery_protection>
        <enable_liveliness_protection>true</enable_liveliness_protection>
        <enable_read_access_control>true</enable_read_access_control>
        <enable_write_access_control>true</enable_write_access_control>
        <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
        <data_protection_kind>ENCRYPT</data_protection_kind>
      </topic_rule>"
    rules="${rules}${rule}
"
  done
  cat <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id_range><min>0</min><max>232</max></id_range></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>ENCRYPT</rtps_protection_kind>
      <topic_access_rules>
${rules}      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
}

# permissions_xml ENCLAVE: the grant for subject CN=ENCLAVE.
permissions_xml() {
  local from to
  from="$(date -u -d '-1 day' +%Y-%m-%dT%H:%M:%S)"
  to="$(date -u -d "+$DAYS days" +%Y-%m-%dT%H:%M:%S)"
  cat <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-Security/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="$1">
      <subject_name>CN=$1</subject_name>
      <validity><not_before>$from</not_before><not_after>$to</not_after></validity>
      <allow_rule>
        <domains><id_range><min>0</min><max>232</max></id_range></domains>
        <publish><topics><topic>*</topic></topics></publish>
        <subscribe><topics><topic>*</topic></topics></subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
EOF
}

# make_enclave /a/b: identity, permissions and the shared files in DIR/enclaves/a/b.
make_enclave() {
  local name="$1" d
  case "$name" in /*) ;; *) name="/$name" ;; esac
  [[ "$name" =~ ^(/[A-Za-z0-9_]+)+$ ]] || { say "bad enclave name $1 (want /a/b, [A-Za-z0-9_])"; exit 2; }
  d="$DIR/enclaves${name}"
  if [ -f "$d/permissions.p7s" ] && [ "${RZ_KEYSTORE_FORCE:-0}" != 1 ]; then say "enclave $name exists"; return 0; fi
  mkdir -p "$d"
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$d/key.pem" 2>/dev/null
  openssl req -new -key "$d/key.pem" -out "$d/req.pem" -subj "/CN=${name//\//\\/}"
  openssl x509 -req -in "$d/req.pem" -CA "$DIR/public/identity_ca.cert.pem" \
    -CAkey "$DIR/private/identity_ca.key.pem" -CAcreateserial -sha256 -days "$DAYS" \
    -out "$d/cert.pem" 2>/dev/null
  rm -f "$d/req.pem"
  cp "$DIR/public/identity_ca.cert.pem" "$DIR/public/permissions_ca.cert.pem" "$DIR/enclaves/governance.p7s" "$d/"
  permissions_xml "$name" > "$d/permissions.xml"
  sign "$d/permissions.xml" "$d/permissions.p7s"
  say "made enclave $name ($(openssl x509 -in "$d/cert.pem" -noout -subject))"
}

make_ca identity_ca
make_ca permissions_ca
if [ ! -f "$DIR/enclaves/governance.p7s" ]; then
  governance_xml > "$DIR/enclaves/governance.xml"
  sign "$DIR/enclaves/governance.xml" "$DIR/enclaves/governance.p7s"
  say "made the governance"
fi
for e in "$@"; do make_enclave "$e"; done
rm -f "$DIR/public/"*.srl
