<nodes>
    <node id="n0" x="0.0" y="0.0" type="priority"/>
    <node id="n1" x="5100.000000" y="0.0" type="priority"/>
</nodes>
