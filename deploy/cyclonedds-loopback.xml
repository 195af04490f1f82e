<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS 0.10 configuration for tests and benchmarks on one host:
     the loopback interface only (the machine's other interface would get
     multicast otherwise), no multicast at all, peers found by unicast on
     localhost, and room for many DDS processes on the host (each takes one
     participant index; Cyclone's default maximum is 9).
     Use: CYCLONEDDS_URI=file://$PWD/deploy/cyclonedds-loopback.xml, or
     ccrd's dds.cyclone_config. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>60</MaxAutoParticipantIndex>
      <Peers>
        <Peer address="localhost"/>
      </Peers>
    </Discovery>
  </Domain>
</CycloneDDS>
