<?xml version="1.0" encoding="UTF-8"?>
<!-- Cyclone DDS 0.10 configuration for the lab network (an example: edit the
     interface name and, if wanted, the domain id). ccrd reads it from its
     config file's dds.cyclone_config, the tools from
     CYCLONEDDS_URI=file:///path/to/cyclonedds-lab.xml.

     The robot drivers, the tracker, ccrd and the workstations (RViz2,
     loggers) are on one lab LAN. Discovery by multicast on that one
     interface: nothing to list per host, and a new workstation finds the
     others by itself. Everything else (e.g. a second NIC to the hospital
     network or the internet) is left out by naming the interface. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <!-- "any": every domain id uses these settings; ccrd's --dds-domain
       chooses one (all parties of one lab set-up must use the same). -->
  <Domain Id="any">
    <General>
      <Interfaces>
        <!-- The lab interface only (see `ip -br link`); multicast must work
             on it (switches with IGMP snooping need a querier). -->
        <NetworkInterface name="eth1" multicast="true"/>
      </Interfaces>
      <!-- Multicast for discovery (SPDP) and for data to many readers. Use
           "spdp" to multicast only discovery and send data by unicast, if
           the switch handles multicast badly. -->
      <AllowMulticast>true</AllowMulticast>
      <!-- Keep multicast on the LAN segment. -->
      <MulticastTimeToLive>1</MulticastTimeToLive>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <!-- One index per DDS process on a host; the default maximum of 9 is
           too few for a workstation running several tools. -->
      <MaxAutoParticipantIndex>30</MaxAutoParticipantIndex>
      <!-- How often participants announce themselves; a peer that misses
           its lease (default 10 s) is dropped. ccrd's own staleness
           (dds.stale_after_ms) reacts much faster than this. -->
      <SPDPInterval>1s</SPDPInterval>
    </Discovery>
    <Tracing>
      <!-- "config,discovery" or "finest" to debug; the log goes to Verbosity's file. -->
      <Verbosity>warning</Verbosity>
      <OutputFile>stderr</OutputFile>
    </Tracing>
  </Domain>
</CycloneDDS>
