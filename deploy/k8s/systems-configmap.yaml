# The systems every replica serves from its start, whatever registrations
# clients made: one NAME.json case file a key, registered under the id NAME
# (ccrd --systems-dir, the Deployment mounts this ConfigMap there). A client
# asks for one by id with no RegisterSystem: {"system_id": "paper_pair",
# "actuation": [...]}. Edit it, then restart the pods (kubectl rollout
# restart deployment/ccrd -n ccr): ccrd reads the folder at start only.
apiVersion: v1
kind: ConfigMap
metadata:
  name: ccrd-systems
  namespace: ccr
  labels: {app.kubernetes.io/name: ccrd}
data:
  paper_pair.json: |
    {
      "robots": [
        {
          "name": "operative",
          "base": {
            "position_mm": [0, 0, 0]
          },
          "segments": [
            {
              "name": "proximal",
              "length_mm": 1000,
              "ei1_nmm2": 620,
              "ei2_nmm2": 810,
              "gj_nmm2": 540
            },
            {
              "name": "distal",
              "length_mm": 77,
              "ei1_nmm2": 190,
              "ei2_nmm2": 420,
              "gj_nmm2": 230,
              "steerable": true
            },
            {
              "name": "tip",
              "length_mm": 20,
              "ei1_nmm2": 1850,
              "ei2_nmm2": 2420,
              "gj_nmm2": 1160
            }
          ],
          "actuation": {
            "insertion_mm": 100,
            "rotation_rad": 0,
            "curvature_per_mm": 0.02
          }
        },
        {
          "name": "supportive",
          "base": {
            "position_mm": [40, 0, 0]
          },
          "segments": [
            {
              "name": "proximal",
              "length_mm": 1000,
              "ei1_nmm2": 620,
              "ei2_nmm2": 810,
              "gj_nmm2": 540
            },
            {
              "name": "distal",
              "length_mm": 77,
              "ei1_nmm2": 190,
              "ei2_nmm2": 420,
              "gj_nmm2": 230,
              "steerable": true
            },
            {
              "name": "tip",
              "length_mm": 20,
              "ei1_nmm2": 1850,
              "ei2_nmm2": 2420,
              "gj_nmm2": 1160
            }
          ],
          "actuation": {
            "insertion_mm": 40,
            "rotation_rad": 0,
            "curvature_per_mm": -0.02
          }
        }
      ],
      "couplings": [
        {
          "kind": "WELD",
          "a": {
            "robot": "operative",
            "segment_end": "proximal"
          },
          "b": {
            "robot": "supportive",
            "segment_end": "tip"
          },
          "offset_mm": [2.4, 0, 0]
        }
      ]
    }
