# The panodecomp pool and its workers on NATS: a shared folder (a ReadWriteMany volume:
# inputs, outputs and the artifact folder), the pool (one replica: it feeds jobs and counts
# item ends) and the workers (a Deployment: scale it with
# `kubectl scale deployment/panodecomp-worker --replicas=N`). Each worker keeps its sled
# cache on an emptyDir (local to its node). The image is built from this repository (see
# deploy/README.md); it holds /usr/local/bin/panodecomp and /opt/panodecomp/models.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: panodecomp-shared
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests: { storage: 500Gi }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: panodecomp-pool
  labels: { app: panodecomp-pool }
spec:
  replicas: 1
  strategy: { type: Recreate }
  selector:
    matchLabels: { app: panodecomp-pool }
  template:
    metadata:
      labels: { app: panodecomp-pool }
    spec:
      containers:
        - name: pool
          image: registry.example.com/panodecomp:latest
          command: ["/bin/sh", "-c"]
          args:
            - printf 'panodecomp:%s\n' "$NATS_PASSWORD" > /tmp/nats.creds &&
              exec panodecomp serve --nats nats://nats:4222 --creds /tmp/nats.creds --pool panodecomp
          env:
            - name: NATS_PASSWORD
              valueFrom: { secretKeyRef: { name: panodecomp-nats, key: password } }
            - { name: RUST_LOG, value: info }
          resources:
            requests: { cpu: 250m, memory: 128Mi }
            limits: { memory: 512Mi }
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: panodecomp-worker
  labels: { app: panodecomp-worker }
spec:
  replicas: 3
  selector:
    matchLabels: { app: panodecomp-worker }
  template:
    metadata:
      labels: { app: panodecomp-worker }
    spec:
      # SIGTERM lets a worker finish the item in hand; a longer stage is redelivered.
      terminationGracePeriodSeconds: 120
      containers:
        - name: worker
          image: registry.example.com/panodecomp:latest
          workingDir: /opt/panodecomp
          command: ["/bin/sh", "-c"]
          args:
            - printf 'panodecomp:%s\n' "$NATS_PASSWORD" > /tmp/nats.creds &&
              exec panodecomp worker --nats nats://nats:4222 --creds /tmp/nats.creds --pool panodecomp --slots 1 --state /cache/worker
          env:
            - name: NATS_PASSWORD
              valueFrom: { secretKeyRef: { name: panodecomp-nats, key: password } }
            - { name: RUST_LOG, value: info }
            - { name: RAYON_NUM_THREADS, value: "2" }
          resources:
            requests: { cpu: "2", memory: 2Gi }
            limits: { memory: 4Gi }
          volumeMounts:
            - { name: shared, mountPath: /srv/panoramas }
            - { name: cache, mountPath: /cache }
      volumes:
        - name: shared
          persistentVolumeClaim: { claimName: panodecomp-shared }
        - name: cache
          emptyDir: { sizeLimit: 20Gi }
