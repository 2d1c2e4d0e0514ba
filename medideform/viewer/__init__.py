"""The animation page: its HTML template and the viewer bundle (three.js + GLTFLoader +
OrbitControls, MIT licence in THREE-LICENSE.txt), built by scripts/build-viewer.sh."""
